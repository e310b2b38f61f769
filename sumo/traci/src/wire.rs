//! TraCI's wire format: big-endian integers and doubles, length-prefixed strings, and typed
//! values (a type byte, then the value), as SUMO's TraCI protocol documentation defines them.

/// Type bytes of typed values.
pub mod types {
    pub const POSITION_2D: u8 = 0x01;
    pub const POLYGON: u8 = 0x06;
    pub const UBYTE: u8 = 0x07;
    pub const BYTE: u8 = 0x08;
    pub const INTEGER: u8 = 0x09;
    pub const DOUBLE: u8 = 0x0B;
    pub const STRING: u8 = 0x0C;
    pub const STRING_LIST: u8 = 0x0E;
    pub const COMPOUND: u8 = 0x0F;
    pub const DOUBLE_LIST: u8 = 0x10;
    pub const COLOR: u8 = 0x11;
}

/// A typed value, as SUMO sends and receives them.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Position2d { x: f64, y: f64 },
    Polygon(Vec<(f64, f64)>),
    UByte(u8),
    Byte(i8),
    Int(i32),
    Double(f64),
    Str(String),
    StrList(Vec<String>),
    Compound(Vec<Value>),
    DoubleList(Vec<f64>),
    Color([u8; 4]),
}

impl Value {
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Double(v) => Some(*v),
            Value::Int(v) => Some(f64::from(*v)),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    pub fn as_str_list(&self) -> Option<&[String]> {
        match self {
            Value::StrList(list) => Some(list),
            _ => None,
        }
    }

    pub fn as_position(&self) -> Option<(f64, f64)> {
        match self {
            Value::Position2d { x, y } => Some((*x, *y)),
            _ => None,
        }
    }

    /// What kind of value this is, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Position2d { .. } => "position",
            Value::Polygon(_) => "polygon",
            Value::UByte(_) => "ubyte",
            Value::Byte(_) => "byte",
            Value::Int(_) => "int",
            Value::Double(_) => "double",
            Value::Str(_) => "string",
            Value::StrList(_) => "string list",
            Value::Compound(_) => "compound",
            Value::DoubleList(_) => "double list",
            Value::Color(_) => "color",
        }
    }
}

/// Why bytes from SUMO are not a TraCI message.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("message ends at byte {at}, {needed} more expected")]
    Truncated { at: usize, needed: usize },
    #[error("unknown value type 0x{0:02x}")]
    UnknownType(u8),
    #[error("a length of {0} is negative or larger than the message")]
    BadLength(i64),
    #[error("a string is not UTF-8")]
    NotUtf8,
    #[error("values nested deeper than {0} compounds")]
    TooDeep(usize),
}

/// Compounds nested deeper than this are refused (SUMO's answers nest two levels at most).
const MAX_DEPTH: usize = 8;

/// Appends the wire form of values to a buffer.
#[derive(Clone, Debug, Default)]
pub struct Writer {
    pub bytes: Vec<u8>,
}

impl Writer {
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes.push(v);
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_be_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_be_bytes());
        self
    }

    /// A string without its type byte: length, then UTF-8 bytes.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.i32(wire_len(s.len()));
        self.bytes.extend_from_slice(s.as_bytes());
        self
    }

    /// A value with its type byte.
    pub fn value(&mut self, value: &Value) -> &mut Self {
        match value {
            Value::Position2d { x, y } => {
                self.u8(types::POSITION_2D).f64(*x).f64(*y);
            }
            Value::Polygon(points) => {
                self.u8(types::POLYGON);
                match u8::try_from(points.len()) {
                    Ok(n) if n > 0 => self.u8(n),
                    _ => self.u8(0).i32(wire_len(points.len())),
                };
                for (x, y) in points {
                    self.f64(*x).f64(*y);
                }
            }
            Value::UByte(v) => {
                self.u8(types::UBYTE).u8(*v);
            }
            Value::Byte(v) => {
                self.u8(types::BYTE).u8(v.to_be_bytes()[0]);
            }
            Value::Int(v) => {
                self.u8(types::INTEGER).i32(*v);
            }
            Value::Double(v) => {
                self.u8(types::DOUBLE).f64(*v);
            }
            Value::Str(s) => {
                self.u8(types::STRING).string(s);
            }
            Value::StrList(list) => {
                self.u8(types::STRING_LIST).i32(wire_len(list.len()));
                for s in list {
                    self.string(s);
                }
            }
            Value::Compound(items) => {
                self.u8(types::COMPOUND).i32(wire_len(items.len()));
                for item in items {
                    self.value(item);
                }
            }
            Value::DoubleList(list) => {
                self.u8(types::DOUBLE_LIST).i32(wire_len(list.len()));
                for v in list {
                    self.f64(*v);
                }
            }
            Value::Color(rgba) => {
                self.u8(types::COLOR);
                self.bytes.extend_from_slice(rgba);
            }
        }
        self
    }
}

/// Lengths on the wire are 32-bit; nothing this client sends comes near that.
fn wire_len(n: usize) -> i32 {
    i32::try_from(n).unwrap_or(i32::MAX)
}

/// Reads values off a received message, every read checked against its end.
#[derive(Clone, Debug)]
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }

    pub fn position(&self) -> usize {
        self.pos
    }

    pub fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        if self.remaining() < n {
            return Err(WireError::Truncated {
                at: self.bytes.len(),
                needed: n - self.remaining(),
            });
        }
        let out = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    pub fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.take(1)?[0])
    }

    pub fn i32(&mut self) -> Result<i32, WireError> {
        Ok(i32::from_be_bytes(self.array()?))
    }

    pub fn f64(&mut self) -> Result<f64, WireError> {
        Ok(f64::from_be_bytes(self.array()?))
    }

    /// A count of items each at least `item_bytes` long: refused when the message cannot
    /// hold that many, so a corrupt count never allocates.
    fn count(&mut self, item_bytes: usize) -> Result<usize, WireError> {
        let n = self.i32()?;
        let fits = usize::try_from(n)
            .ok()
            .filter(|n| n.saturating_mul(item_bytes.max(1)) <= self.remaining());
        fits.ok_or(WireError::BadLength(i64::from(n)))
    }

    pub fn string(&mut self) -> Result<String, WireError> {
        let n = self.count(1)?;
        let bytes = self.take(n)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| WireError::NotUtf8)
    }

    /// A command's length: one byte, or a zero byte and then 32 bits.
    pub fn length(&mut self) -> Result<usize, WireError> {
        match self.u8()? {
            0 => {
                let n = self.i32()?;
                usize::try_from(n).map_err(|_| WireError::BadLength(i64::from(n)))
            }
            n => Ok(usize::from(n)),
        }
    }

    /// A typed value.
    pub fn value(&mut self) -> Result<Value, WireError> {
        self.value_at(0)
    }

    fn value_at(&mut self, depth: usize) -> Result<Value, WireError> {
        if depth > MAX_DEPTH {
            return Err(WireError::TooDeep(MAX_DEPTH));
        }
        let type_byte = self.u8()?;
        Ok(match type_byte {
            types::POSITION_2D => Value::Position2d {
                x: self.f64()?,
                y: self.f64()?,
            },
            types::POLYGON => {
                let n = match self.u8()? {
                    0 => self.count(16)?,
                    n => usize::from(n),
                };
                let mut points = Vec::with_capacity(n.min(self.remaining() / 16));
                for _ in 0..n {
                    points.push((self.f64()?, self.f64()?));
                }
                Value::Polygon(points)
            }
            types::UBYTE => Value::UByte(self.u8()?),
            types::BYTE => Value::Byte(i8::from_be_bytes([self.u8()?])),
            types::INTEGER => Value::Int(self.i32()?),
            types::DOUBLE => Value::Double(self.f64()?),
            types::STRING => Value::Str(self.string()?),
            types::STRING_LIST => {
                let n = self.count(4)?;
                let mut list = Vec::with_capacity(n);
                for _ in 0..n {
                    list.push(self.string()?);
                }
                Value::StrList(list)
            }
            types::COMPOUND => {
                let n = self.count(1)?;
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.value_at(depth + 1)?);
                }
                Value::Compound(items)
            }
            types::DOUBLE_LIST => {
                let n = self.count(8)?;
                let mut list = Vec::with_capacity(n);
                for _ in 0..n {
                    list.push(self.f64()?);
                }
                Value::DoubleList(list)
            }
            types::COLOR => Value::Color(self.array()?),
            other => return Err(WireError::UnknownType(other)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_survives_a_round_trip() {
        let values = [
            Value::Position2d { x: 1.5, y: -2.25 },
            Value::Polygon(vec![(0.0, 1.0), (2.0, 3.0)]),
            Value::Polygon((0..300).map(|i| (f64::from(i), 0.5)).collect()),
            Value::UByte(200),
            Value::Byte(-3),
            Value::Int(-123_456),
            Value::Double(13.89),
            Value::Str("h1 ü".into()),
            Value::StrList(vec!["a".into(), String::new(), "c_0".into()]),
            Value::Compound(vec![Value::Int(2), Value::Str("x".into())]),
            Value::DoubleList(vec![0.1, 0.2]),
            Value::Color([1, 2, 3, 255]),
        ];
        for value in values {
            let mut w = Writer::default();
            w.value(&value);
            let mut r = Reader::new(&w.bytes);
            assert_eq!(r.value(), Ok(value.clone()), "{value:?}");
            assert_eq!(r.remaining(), 0);
        }
    }

    #[test]
    fn the_wire_form_is_big_endian_with_type_bytes() {
        let mut w = Writer::default();
        w.value(&Value::Int(1)).value(&Value::Str("ab".into()));
        assert_eq!(w.bytes, [0x09, 0, 0, 0, 1, 0x0C, 0, 0, 0, 2, b'a', b'b']);
        let mut long = Writer::default();
        long.value(&Value::Polygon(vec![(0.0, 0.0); 256]));
        assert_eq!(&long.bytes[..6], &[0x06, 0, 0, 0, 1, 0]);
    }

    #[test]
    fn corrupt_messages_are_refused_without_allocating() {
        // A string list claiming two billion entries in a ten-byte message.
        let bytes = [0x0E, 0x7F, 0xFF, 0xFF, 0xFF, 0, 0, 0, 0, 0];
        assert!(matches!(
            Reader::new(&bytes).value(),
            Err(WireError::BadLength(_))
        ));
        assert_eq!(
            Reader::new(&[0x0B, 0, 0]).value(),
            Err(WireError::Truncated { at: 3, needed: 6 })
        );
        assert_eq!(
            Reader::new(&[0x42]).value(),
            Err(WireError::UnknownType(0x42))
        );
        assert_eq!(
            Reader::new(&[0x0C, 0, 0, 0, 1, 0xFF]).value(),
            Err(WireError::NotUtf8)
        );
        let mut nested = vec![];
        for _ in 0..20 {
            nested.extend_from_slice(&[0x0F, 0, 0, 0, 1]);
        }
        nested.extend_from_slice(&[0x07, 1]);
        assert_eq!(
            Reader::new(&nested).value(),
            Err(WireError::TooDeep(MAX_DEPTH))
        );
    }
}
