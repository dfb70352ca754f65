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

/// The f32 values of an array, decoded straight from the message bytes
/// (bincode's borrowing decoder hands us a slice: one copy, no detour
/// through a byte vector).
struct F32Values(Vec<f32>);

fn f32s_from_le(bytes: &[u8]) -> Option<Vec<f32>> {
    if bytes.len() % 4 != 0 {
        return None;
    }
    Some(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

impl<'de> Deserialize<'de> for F32Values {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = F32Values;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string of little-endian f32 values")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<F32Values, E> {
                f32s_from_le(v).map(F32Values).ok_or_else(|| {
                    E::custom(format!("f32 array payload of {} bytes is not a multiple of 4", v.len()))
                })
            }
            fn visit_borrowed_bytes<E: serde::de::Error>(self, v: &'de [u8]) -> Result<F32Values, E> {
                self.visit_bytes(v)
            }
            fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<F32Values, E> {
                self.visit_bytes(&v)
            }
        }
        d.deserialize_bytes(V)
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
        // On little-endian machines the in-memory f32s already are the wire
        // bytes: no copy before bincode's own.
        #[cfg(target_endian = "little")]
        let bytes: std::borrow::Cow<[u8]> = std::borrow::Cow::Borrowed(bytemuck::cast_slice(&self.data));
        #[cfg(not(target_endian = "little"))]
        let bytes: std::borrow::Cow<[u8]> = std::borrow::Cow::Owned(self.data.iter().flat_map(|v| v.to_le_bytes()).collect());
        Wire { shape: self.shape.clone(), bytes: ByteSlice(&bytes) }.serialize(s)
    }
}

impl<'de> Deserialize<'de> for F32Array {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let w = Wire::<F32Values>::deserialize(d)?;
        Ok(F32Array { shape: w.shape, data: w.bytes.0 })
    }
}
