//! Columnar f32 arrays, sent as raw little-endian bytes (one memcpy-sized
//! copy each way rather than a per-element encode).
use crate::error::ValidationError;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A dense row-major f32 tensor with its shape.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct F32Array {
    pub shape: Vec<u32>,
    pub data: Vec<f32>,
}

impl F32Array {
    pub fn new(shape: Vec<u32>, data: Vec<f32>) -> Self {
        Self { shape, data }
    }
    pub fn zeros(shape: &[u32]) -> Self {
        let n = shape.iter().map(|&d| d as usize).product();
        Self { shape: shape.to_vec(), data: vec![0.0; n] }
    }
    /// Number of elements the shape promises (saturating: a hostile shape
    /// whose product overflows can never match the data it came with).
    pub fn numel(&self) -> usize {
        self.shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d as usize)).unwrap_or(usize::MAX)
    }
    /// Shape and data agree and every value is finite.
    pub fn check(&self, field: &'static str) -> Result<(), ValidationError> {
        if self.numel() != self.data.len() {
            return Err(ValidationError::ShapeMismatch {
                field,
                shape: self.shape.clone(),
                expected: self.numel(),
                found: self.data.len(),
            });
        }
        if let Some((index, &value)) = self.data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ValidationError::NonFinite { field, index, value });
        }
        Ok(())
    }
    /// [`check`](Self::check) plus an exact expected shape.
    pub fn check_shape(&self, field: &'static str, expected: &[u32]) -> Result<(), ValidationError> {
        if self.shape != expected {
            return Err(ValidationError::WrongShape { field, expected: expected.to_vec(), found: self.shape.clone() });
        }
        self.check(field)
    }
}

#[derive(Serialize, Deserialize)]
struct Wire<B> {
    shape: Vec<u32>,
    bytes: B,
}

struct RawBytes(Vec<u8>);

impl<'de> Deserialize<'de> for RawBytes {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = RawBytes;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string of little-endian f32 values")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<RawBytes, E> {
                Ok(RawBytes(v.to_vec()))
            }
            fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<RawBytes, E> {
                Ok(RawBytes(v))
            }
        }
        d.deserialize_byte_buf(V)
    }
}

struct ByteSlice<'a>(&'a [u8]);
impl Serialize for ByteSlice<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(self.0)
    }
}

impl Serialize for F32Array {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut bytes = Vec::with_capacity(self.data.len() * 4);
        for v in &self.data {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        Wire { shape: self.shape.clone(), bytes: ByteSlice(&bytes) }.serialize(s)
    }
}

impl<'de> Deserialize<'de> for F32Array {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let w = Wire::<RawBytes>::deserialize(d)?;
        if w.bytes.0.len() % 4 != 0 {
            return Err(serde::de::Error::custom(format!(
                "f32 array payload of {} bytes is not a multiple of 4",
                w.bytes.0.len()
            )));
        }
        let data = w.bytes.0.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(F32Array { shape: w.shape, data })
    }
}
