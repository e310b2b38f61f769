//! Fixed-capacity UTF-8 text that can live in shared memory.

use crate::SchemaError;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// UTF-8 text of at most `N` bytes stored inline.
///
/// Text longer than `N` is cut at the last character boundary that fits and the value
/// remembers that it was cut ([`BoundedText::was_truncated`]). The bytes come from another
/// process, so every read validates them again ([`BoundedText::as_str`]).
#[repr(C)]
#[derive(Clone, Copy, ZeroCopySend)]
pub struct BoundedText<const N: usize> {
    len: u32,
    // u8 rather than bool: a bool read from foreign memory with a value other than 0/1 is UB.
    truncated: u8,
    reserved: [u8; 3],
    bytes: [u8; N],
}

impl<const N: usize> BoundedText<N> {
    pub const CAPACITY: usize = N;

    pub const fn empty() -> Self {
        Self {
            len: 0,
            truncated: 0,
            reserved: [0; 3],
            bytes: [0; N],
        }
    }

    /// Copies `text`, cutting it on a character boundary if it does not fit.
    pub fn new(text: &str) -> Self {
        let mut cut = text.len().min(N);
        while !text.is_char_boundary(cut) {
            cut -= 1;
        }
        let mut value = Self::empty();
        value.bytes[..cut].copy_from_slice(&text.as_bytes()[..cut]);
        value.len = cut as u32;
        value.truncated = u8::from(cut < text.len());
        value
    }

    /// Builds from raw bytes (e.g. a network packet); they must be valid UTF-8.
    pub fn from_utf8(bytes: &[u8]) -> Result<Self, SchemaError> {
        let text = std::str::from_utf8(bytes).map_err(|error| SchemaError::InvalidUtf8 {
            valid_up_to: error.valid_up_to(),
        })?;
        Ok(Self::new(text))
    }

    /// The text, after checking the stored length and encoding.
    pub fn as_str(&self) -> Result<&str, SchemaError> {
        let len = self.len as usize;
        if len > N {
            return Err(SchemaError::TextLengthOutOfBounds { len, capacity: N });
        }
        std::str::from_utf8(&self.bytes[..len]).map_err(|error| SchemaError::InvalidUtf8 {
            valid_up_to: error.valid_up_to(),
        })
    }

    /// The text with invalid content replaced, for logs only.
    pub fn to_string_lossy(&self) -> String {
        let len = (self.len as usize).min(N);
        String::from_utf8_lossy(&self.bytes[..len]).into_owned()
    }

    pub fn was_truncated(&self) -> bool {
        self.truncated != 0
    }

    pub fn len(&self) -> usize {
        (self.len as usize).min(N)
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Sets the truncation flag (it is never cleared): for text already cut upstream.
    pub fn mark_truncated(mut self, truncated: bool) -> Self {
        self.truncated |= u8::from(truncated);
        self
    }

    /// Writes raw bytes without validation; only for tests of the reader's checks.
    #[doc(hidden)]
    pub fn set_raw_for_test(&mut self, bytes: &[u8], len: u32) {
        let n = bytes.len().min(N);
        self.bytes[..n].copy_from_slice(&bytes[..n]);
        self.len = len;
    }
}

impl<const N: usize> Default for BoundedText<N> {
    fn default() -> Self {
        Self::empty()
    }
}

impl<const N: usize> PartialEq for BoundedText<N> {
    fn eq(&self, other: &Self) -> bool {
        self.len == other.len
            && self.truncated == other.truncated
            && self.bytes[..self.len()] == other.bytes[..other.len()]
    }
}

impl<const N: usize> std::fmt::Debug for BoundedText<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.to_string_lossy())?;
        if self.was_truncated() {
            write!(f, " (truncated)")?;
        }
        Ok(())
    }
}
