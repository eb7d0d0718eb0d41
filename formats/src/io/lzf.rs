//! LZF (Marc Lehmann's liblzf format), as PCD `binary_compressed` uses it.
//!
//! Written here because the LZF crates on the registry are deprecated or unmaintained; the
//! format is two opcodes. Control byte `c < 32`: `c + 1` literal bytes follow. Otherwise a back
//! reference: length `(c >> 5) + 2` (with `7` meaning "add the next byte"), distance
//! `((c & 31) << 8 | next) + 1`.

/// Why a stream could not be decompressed: the offset in the compressed data and the reason.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LzfError {
    /// Offset of the bad opcode in the compressed bytes.
    pub offset: usize,
    /// What was wrong.
    pub message: &'static str,
}

const MAX_OFFSET: usize = 1 << 13;
const MAX_REF_LEN: usize = 7 + 255 + 2;
const MAX_LITERAL: usize = 32;

/// Decompresses `input` into exactly `expected_len` bytes.
pub fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, LzfError> {
    // A 3-byte back reference expands to at most 264 bytes: reserve no more than the input allows.
    let mut out: Vec<u8> =
        Vec::with_capacity(expected_len.min(input.len().saturating_mul(MAX_REF_LEN)));
    let mut ip = 0;
    while ip < input.len() {
        let at = ip;
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            if ip + len > input.len() {
                return Err(LzfError {
                    offset: at,
                    message: "literal run past the end of the data",
                });
            }
            if out.len() + len > expected_len {
                return Err(LzfError {
                    offset: at,
                    message: "output longer than the stated size",
                });
            }
            out.extend_from_slice(&input[ip..ip + len]);
            ip += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                let Some(&extra) = input.get(ip) else {
                    return Err(LzfError {
                        offset: at,
                        message: "back reference cut off",
                    });
                };
                len += extra as usize;
                ip += 1;
            }
            len += 2;
            let Some(&low) = input.get(ip) else {
                return Err(LzfError {
                    offset: at,
                    message: "back reference cut off",
                });
            };
            ip += 1;
            let distance = ((ctrl & 0x1f) << 8 | low as usize) + 1;
            if distance > out.len() {
                return Err(LzfError {
                    offset: at,
                    message: "back reference before the start of the output",
                });
            }
            if out.len() + len > expected_len {
                return Err(LzfError {
                    offset: at,
                    message: "output longer than the stated size",
                });
            }
            let start = out.len() - distance;
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != expected_len {
        return Err(LzfError {
            offset: input.len(),
            message: "output shorter than the stated size",
        });
    }
    Ok(out)
}

/// Compresses `input` (greedy matching over a hash of 3-byte prefixes).
pub fn compress(input: &[u8]) -> Vec<u8> {
    const HASH_BITS: u32 = 14;
    let mut table = vec![usize::MAX; 1 << HASH_BITS];
    let mut out = Vec::with_capacity(input.len() / 2 + 16);
    let mut literal_start = 0;
    let mut ip = 0;
    let hash = |p: usize| {
        let v = (input[p] as u32) << 16 | (input[p + 1] as u32) << 8 | input[p + 2] as u32;
        (v.wrapping_mul(2654435761) >> (32 - HASH_BITS)) as usize
    };
    let flush = |out: &mut Vec<u8>, from: usize, to: usize| {
        for chunk in input[from..to].chunks(MAX_LITERAL) {
            out.push((chunk.len() - 1) as u8);
            out.extend_from_slice(chunk);
        }
    };
    while ip + 2 < input.len() {
        let h = hash(ip);
        let candidate = table[h];
        table[h] = ip;
        if candidate != usize::MAX
            && ip - candidate <= MAX_OFFSET
            && input[candidate..candidate + 3] == input[ip..ip + 3]
        {
            let max_len = MAX_REF_LEN.min(input.len() - ip);
            let mut len = 3;
            while len < max_len && input[candidate + len] == input[ip + len] {
                len += 1;
            }
            flush(&mut out, literal_start, ip);
            let distance = ip - candidate - 1;
            let coded = len - 2;
            if coded < 7 {
                out.push(((coded << 5) | (distance >> 8)) as u8);
            } else {
                out.push(((7 << 5) | (distance >> 8)) as u8);
                out.push((coded - 7) as u8);
            }
            out.push(distance as u8);
            ip += len;
            literal_start = ip;
        } else {
            ip += 1;
        }
    }
    flush(&mut out, literal_start, input.len());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_repetitive_and_random_data() {
        let mut state = 12345u64;
        let random: Vec<u8> = (0..5000)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 56) as u8
            })
            .collect();
        let repetitive: Vec<u8> = (0..20000).map(|i| (i % 7) as u8 * 3).collect();
        for data in [
            random,
            repetitive,
            vec![],
            vec![9],
            vec![1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
        ] {
            let packed = compress(&data);
            assert_eq!(decompress(&packed, data.len()).unwrap(), data);
        }
        let long: Vec<u8> = vec![0; 100_000];
        assert!(
            compress(&long).len() < 1200,
            "zeros compress to 3 bytes per 264"
        );
    }

    #[test]
    fn rejects_broken_streams() {
        assert!(decompress(&[5, 1, 2], 6).is_err());
        assert!(decompress(&[0x20, 0x00], 3).is_err());
        assert!(decompress(&[0, 7], 2).is_err());
        assert!(decompress(&[0, 7, 0x20, 0x00], 3).is_err());
    }
}
