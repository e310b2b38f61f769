//! How a memory file stores its values: little-endian f32 blobs, and the CRC32 checksums of
//! experience and record rows that `MemoryStore::load` checks.

pub(crate) fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

pub(crate) fn bytes_f32(bytes: &[u8]) -> Option<Vec<f32>> {
    bytes.len().is_multiple_of(4).then(|| {
        bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    })
}

pub(crate) fn experience_crc(text: &str, embedding: &[u8]) -> i64 {
    let mut h = crc32fast::Hasher::new();
    h.update(text.as_bytes());
    h.update(&[0]);
    h.update(embedding);
    h.finalize() as i64
}

pub(crate) struct RecordRow<'a> {
    pub(crate) scenario: u8,
    pub(crate) block_style: u8,
    pub(crate) features: &'a [u8],
    pub(crate) experience_id: i64,
    pub(crate) intent: u8,
    pub(crate) style: u8,
    pub(crate) instruction: &'a str,
    pub(crate) ehmi: &'a str,
    pub(crate) action: u8,
    pub(crate) episode_seed: i64,
    pub(crate) step: i64,
    pub(crate) model_tag: &'a str,
    /// `None`: a row without it (schema 1), whose checksum never covered it.
    pub(crate) said_intent: Option<u8>,
    /// `None`: an unreflected record, or a row older than schema 3.
    pub(crate) reflection: Option<&'a str>,
}

impl RecordRow<'_> {
    pub(crate) fn crc(&self) -> i64 {
        let mut h = crc32fast::Hasher::new();
        h.update(&[
            self.scenario,
            self.block_style,
            self.intent,
            self.style,
            self.action,
        ]);
        h.update(self.features);
        h.update(&self.experience_id.to_le_bytes());
        for text in [self.instruction, self.ehmi, self.model_tag] {
            h.update(text.as_bytes());
            h.update(&[0]);
        }
        h.update(&self.episode_seed.to_le_bytes());
        h.update(&self.step.to_le_bytes());
        if let Some(code) = self.said_intent {
            h.update(&[code]);
        }
        if let Some(text) = self.reflection {
            h.update(text.as_bytes());
        }
        h.finalize() as i64
    }
}
