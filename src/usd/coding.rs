//! The two compressions of the USD crate format: LZ4 blocks framed as OpenUSD's `TfFastCompression`
//! does, and the integer coding that `Usd_IntegerCompression` applies before LZ4.
//!
//! # LZ4 framing
//!
//! A leading byte gives the chunk count: 0 means one LZ4 block follows (the whole rest of the
//! buffer); n > 0 means n chunks, each an `i32` compressed size and then that many bytes of one LZ4
//! block of at most [`LZ4_MAX_INPUT_SIZE`] bytes uncompressed.
//!
//! # Integer coding
//!
//! The integers are replaced by their differences to the previous one (the first to 0). The most
//! common difference is written first (as `i32`, or `i64` for 64-bit integers); then two bits per
//! integer, four to a byte, low bits first: 0 the common difference, 1 a small integer (`i8`, or
//! `i16` for 64-bit), 2 a medium one (`i16` / `i32`), 3 a full one (`i32` / `i64`); then the small,
//! medium and full differences in order. Differences wrap (two's complement), like the format's C++.
//! Ties for the most common difference go to the larger value. The result is then LZ4-framed.
//!
//! Decoding checks every length against the bytes present, so a corrupt buffer is an error and never
//! a panic or an allocation larger than the buffer can describe.

/// LZ4's largest block input (`LZ4_MAX_INPUT_SIZE`).
pub const LZ4_MAX_INPUT_SIZE: usize = 0x7E00_0000;

/// LZ4 expands at most about 255:1; a decoded size larger than this times the input is corrupt.
const LZ4_MAX_RATIO: usize = 255;

/// Why a compressed buffer could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct CodingError(pub String);

fn fail<T>(reason: impl Into<String>) -> Result<T, CodingError> {
    Err(CodingError(reason.into()))
}

/// Frames `input` as `TfFastCompression::CompressToBuffer` does.
pub fn lz4_compress(input: &[u8]) -> Vec<u8> {
    if input.len() <= LZ4_MAX_INPUT_SIZE {
        let mut out = vec![0u8];
        out.extend_from_slice(&lz4_flex::block::compress(input));
        return out;
    }
    let chunks: Vec<&[u8]> = input.chunks(LZ4_MAX_INPUT_SIZE).collect();
    let mut out = vec![chunks.len() as u8];
    for chunk in chunks {
        let block = lz4_flex::block::compress(chunk);
        out.extend_from_slice(&(block.len() as i32).to_le_bytes());
        out.extend_from_slice(&block);
    }
    out
}

/// Undoes [`lz4_compress`]: at most `max_output` bytes, which the caller knows from the format.
pub fn lz4_decompress(input: &[u8], max_output: usize) -> Result<Vec<u8>, CodingError> {
    let Some((&chunk_count, mut rest)) = input.split_first() else {
        return fail("empty compressed buffer");
    };
    let bound = input.len().saturating_mul(LZ4_MAX_RATIO).saturating_add(16);
    let mut out = vec![0u8; max_output.min(bound)];
    let mut filled = 0;
    if chunk_count == 0 {
        filled = lz4_flex::block::decompress_into(rest, &mut out).map_err(|e| CodingError(format!("corrupt LZ4 block: {e}")))?;
    } else {
        for _ in 0..chunk_count {
            let Some((size, tail)) = rest.split_first_chunk::<4>() else {
                return fail("truncated LZ4 chunk header");
            };
            let size = i32::from_le_bytes(*size);
            let size = usize::try_from(size).ok().filter(|&s| s <= tail.len()).ok_or_else(|| CodingError(format!("LZ4 chunk size {size} is past the end")))?;
            let end = (filled + LZ4_MAX_INPUT_SIZE).min(out.len());
            filled += lz4_flex::block::decompress_into(&tail[..size], &mut out[filled..end])
                .map_err(|e| CodingError(format!("corrupt LZ4 chunk: {e}")))?;
            rest = &tail[size..];
        }
    }
    out.truncate(filled);
    Ok(out)
}

/// An integer width the coding handles: `i32`/`u32` (small `i8`, medium `i16`) or `i64`/`u64`
/// (small `i16`, medium `i32`).
pub trait CodedInt: Copy {
    /// Bytes of the full width.
    const BYTES: usize;
    /// The value as a signed integer of the full width, widened.
    fn to_i64(self) -> i64;
    /// Back from the (wrapped) signed full width.
    fn from_i64(v: i64) -> Self;
}

macro_rules! coded_int {
    ($t:ty, $signed:ty, $bytes:expr) => {
        impl CodedInt for $t {
            const BYTES: usize = $bytes;
            fn to_i64(self) -> i64 {
                self as $signed as i64
            }
            fn from_i64(v: i64) -> Self {
                v as $signed as $t
            }
        }
    };
}
coded_int!(i32, i32, 4);
coded_int!(u32, i32, 4);
coded_int!(i64, i64, 8);
coded_int!(u64, i64, 8);

/// Wrapping difference in the full width.
fn wrapping_delta<I: CodedInt>(current: i64, previous: i64) -> i64 {
    if I::BYTES == 4 { (current as i32).wrapping_sub(previous as i32) as i64 } else { current.wrapping_sub(previous) }
}

fn wrapping_add<I: CodedInt>(a: i64, b: i64) -> i64 {
    if I::BYTES == 4 { (a as i32).wrapping_add(b as i32) as i64 } else { a.wrapping_add(b) }
}

/// Size of the integer coding of `count` integers before LZ4 (the format's bound on it).
pub fn encoded_bound<I: CodedInt>(count: usize) -> usize {
    if count == 0 { 0 } else { I::BYTES + count.div_ceil(4) + count * I::BYTES }
}

/// Integer coding of `ints`, LZ4-framed: what the crate format stores for a compressed integer list.
pub fn compress_ints<I: CodedInt>(ints: &[I]) -> Vec<u8> {
    lz4_compress(&encode_ints(ints))
}

fn encode_ints<I: CodedInt>(ints: &[I]) -> Vec<u8> {
    if ints.is_empty() {
        return Vec::new();
    }
    let mut deltas = Vec::with_capacity(ints.len());
    let mut previous = 0i64;
    for &x in ints {
        let v = x.to_i64();
        deltas.push(wrapping_delta::<I>(v, previous));
        previous = v;
    }
    let mut counts: std::collections::HashMap<i64, usize> = std::collections::HashMap::new();
    let (mut common, mut common_count) = (0i64, 0usize);
    for &d in &deltas {
        let c = counts.entry(d).or_insert(0);
        *c += 1;
        if *c > common_count || (*c == common_count && d > common) {
            common = d;
            common_count = *c;
        }
    }
    let (small, medium) = if I::BYTES == 4 { (i8::MIN as i64..=i8::MAX as i64, i16::MIN as i64..=i16::MAX as i64) } else { (i16::MIN as i64..=i16::MAX as i64, i32::MIN as i64..=i32::MAX as i64) };
    let mut out = Vec::with_capacity(encoded_bound::<I>(ints.len()));
    out.extend_from_slice(&common.to_le_bytes()[..I::BYTES]);
    let codes_start = out.len();
    out.resize(codes_start + ints.len().div_ceil(4), 0);
    for (i, &d) in deltas.iter().enumerate() {
        let code: u8 = if d == common {
            0
        } else if small.contains(&d) {
            out.extend_from_slice(&d.to_le_bytes()[..I::BYTES / 4]);
            1
        } else if medium.contains(&d) {
            out.extend_from_slice(&d.to_le_bytes()[..I::BYTES / 2]);
            2
        } else {
            out.extend_from_slice(&d.to_le_bytes()[..I::BYTES]);
            3
        };
        out[codes_start + i / 4] |= code << (2 * (i % 4));
    }
    out
}

/// Undoes [`compress_ints`] for `count` integers.
pub fn decompress_ints<I: CodedInt>(compressed: &[u8], count: usize) -> Result<Vec<I>, CodingError> {
    if count == 0 {
        return Ok(Vec::new());
    }
    // Two bits per integer at least, at most 255:1 out of LZ4.
    if count.div_ceil(4) > compressed.len().saturating_mul(LZ4_MAX_RATIO).saturating_add(16) {
        return fail(format!("{count} integers cannot come out of {} compressed bytes", compressed.len()));
    }
    let encoded = lz4_decompress(compressed, encoded_bound::<I>(count))?;
    decode_ints(&encoded, count)
}

fn decode_ints<I: CodedInt>(data: &[u8], count: usize) -> Result<Vec<I>, CodingError> {
    let read = |bytes: &[u8]| -> i64 {
        let mut buf = [0u8; 8];
        buf[..bytes.len()].copy_from_slice(bytes);
        let shift = 64 - 8 * bytes.len() as u32;
        (i64::from_le_bytes(buf) << shift) >> shift
    };
    let codes_len = count.div_ceil(4);
    if data.len() < I::BYTES + codes_len {
        return fail("integer coding shorter than its codes");
    }
    let common = read(&data[..I::BYTES]);
    let codes = &data[I::BYTES..I::BYTES + codes_len];
    let mut values = &data[I::BYTES + codes_len..];
    let mut out = Vec::with_capacity(count);
    let mut previous = 0i64;
    for i in 0..count {
        let width = match (codes[i / 4] >> (2 * (i % 4))) & 3 {
            0 => 0,
            1 => I::BYTES / 4,
            2 => I::BYTES / 2,
            _ => I::BYTES,
        };
        let delta = if width == 0 {
            common
        } else {
            let Some((bytes, rest)) = values.split_at_checked(width) else {
                return fail("integer coding ends early");
            };
            values = rest;
            read(bytes)
        };
        previous = wrapping_add::<I>(previous, delta);
        out.push(I::from_i64(previous));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_format_documentation_example_codes_to_twelve_bytes() {
        // OpenUSD's integerCoding.cpp example: diffs [123, 1, 1, 100000, 0, 1, 0], common 1.
        let ints: [i32; 7] = [123, 124, 125, 100125, 100125, 100126, 100126];
        let encoded = encode_ints(&ints);
        assert_eq!(encoded.len(), 4 + 2 + 1 + 4 + 1 + 1);
        assert_eq!(&encoded[..4], &1i32.to_le_bytes());
        assert_eq!(encoded[4], 0b11_00_00_01);
        assert_eq!(encoded[5], 0b01_00_01);
        assert_eq!(decode_ints::<i32>(&encoded, 7).unwrap(), ints);
    }

    #[test]
    fn integers_round_trip_through_lz4() {
        let ids: Vec<i64> = (0..10_000).map(|i| 1000 + i).collect();
        let packed = compress_ints(&ids);
        assert!(packed.len() < 200, "{}", packed.len());
        assert_eq!(decompress_ints::<i64>(&packed, ids.len()).unwrap(), ids);
        let mixed: Vec<i32> = vec![0, -1, 127, -128, 128, 32767, -32768, 40000, i32::MIN, i32::MAX, 5, 5, 5, 5, 5, 5, 5];
        assert_eq!(decompress_ints::<i32>(&compress_ints(&mixed), mixed.len()).unwrap(), mixed);
        let wide: Vec<u64> = vec![0, u64::MAX, 1 << 40, 3, (1 << 40) + 70_000];
        assert_eq!(decompress_ints::<u64>(&compress_ints(&wide), wide.len()).unwrap(), wide);
        let unsigned: Vec<u32> = vec![u32::MAX, 0, 7, u32::MAX - 1];
        assert_eq!(decompress_ints::<u32>(&compress_ints(&unsigned), unsigned.len()).unwrap(), unsigned);
    }

    #[test]
    fn corrupt_buffers_are_errors() {
        let packed = compress_ints(&[1i32, 2, 3, 400, 5]);
        assert!(decompress_ints::<i32>(&packed[..packed.len() - 1], 5).is_err());
        assert!(decompress_ints::<i32>(&packed, 5000).is_err());
        assert!(decompress_ints::<i32>(&[], 1).is_err());
        assert!(decompress_ints::<i64>(&[0], usize::MAX / 2).is_err());
        assert!(lz4_decompress(&[3, 0xff, 0xff, 0xff, 0x7f], 100).is_err());
    }
}
