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
        if let Some(index) = first_non_finite(&self.data) {
            return Err(ValidationError::NonFinite { field, index, value: self.data[index] });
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

/// Index of the first NaN or infinity. Every message is scanned on both
/// encode and decode, so this is on the ingest hot path: blocks are reduced
/// without an early exit (the compiler vectorises that), and only a block
/// that holds a bad value is searched element by element.
pub fn first_non_finite(data: &[f32]) -> Option<usize> {
    const BLOCK: usize = 256;
    // Exponent bits all ones = infinity or NaN.
    const EXP: u32 = 0x7f80_0000;
    for (b, block) in data.chunks(BLOCK).enumerate() {
        let all_finite = block.iter().fold(true, |ok, v| ok & (v.to_bits() & EXP != EXP));
        if !all_finite {
            return block.iter().position(|v| !v.is_finite()).map(|i| b * BLOCK + i);
        }
    }
    None
}

fn f32s_from_le(bytes: &[u8]) -> Option<Vec<f32>> {
    if bytes.len() % 4 != 0 {
        return None;
    }
    #[cfg(target_endian = "little")]
    {
        // The wire bytes are the in-memory f32s: one memcpy into an
        // allocation of the right size (the received buffer need not be
        // 4-byte aligned, so it cannot be reinterpreted in place).
        let n = bytes.len() / 4;
        let mut values: Vec<f32> = Vec::with_capacity(n);
        // SAFETY: the allocation holds `n` f32s = `bytes.len()` bytes; every
        // bit pattern is a valid f32, the regions cannot overlap (fresh
        // allocation), and `set_len` follows the full initialisation.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), values.as_mut_ptr().cast::<u8>(), bytes.len());
            values.set_len(n);
        }
        Some(values)
    }
    #[cfg(not(target_endian = "little"))]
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_non_finite_finds_the_first_bad_value_in_any_block() {
        let clean: Vec<f32> = (0..1000).map(|i| i as f32 * 0.5 - 100.0).collect();
        assert_eq!(first_non_finite(&clean), None);
        assert_eq!(first_non_finite(&[]), None);
        assert_eq!(first_non_finite(&[f32::MAX, f32::MIN, f32::MIN_POSITIVE, -0.0]), None);
        for (at, bad) in [(0, f32::NAN), (255, f32::INFINITY), (256, f32::NEG_INFINITY), (999, -f32::NAN)] {
            let mut v = clean.clone();
            v[at] = bad;
            // A later bad value never hides an earlier one.
            v[999.min(at + 300)] = f32::NAN;
            assert_eq!(first_non_finite(&v), Some(at), "bad value {bad} at {at}");
        }
    }

    #[test]
    fn wire_f32s_round_trip_from_unaligned_bytes() {
        let values = [1.5f32, -2.25, 3.0e-39, f32::MAX];
        let mut bytes = vec![0u8];
        bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
        // Offset by one byte: the received buffer need not be aligned.
        assert_eq!(f32s_from_le(&bytes[1..]).as_deref(), Some(&values[..]));
        assert_eq!(f32s_from_le(&bytes[1..7]), None, "6 bytes are not whole f32s");
    }
}
