//! LZ4-compressed MCAP chunks, decoded in pure Rust (`lz4_flex`) for the streaming reader.
//!
//! MCAP's `lz4` chunks hold LZ4 frames. The reader pushes compressed bytes in pieces; this
//! decoder buffers them until a whole frame is there (its end found by walking the frame's
//! block headers), decodes it, and hands the output out as the reader asks.

use std::io::Read;

use mcap::sans_io::decompressor::{DecompressResult, Decompressor};
use mcap::{McapError, McapResult};

/// The LZ4 frame magic number (little-endian on disk).
const FRAME_MAGIC: u32 = 0x184D_2204;

/// The streaming decoder of one chunk's LZ4 frames.
#[derive(Default)]
pub struct Lz4Decoder {
    /// Compressed bytes not yet decoded.
    input: Vec<u8>,
    /// Decoded bytes not yet handed out, from `output_at`.
    output: Vec<u8>,
    output_at: usize,
}

impl Lz4Decoder {
    /// A decoder ready for its first chunk.
    pub fn new() -> Lz4Decoder {
        Lz4Decoder::default()
    }

    /// Decodes every complete frame at the front of `input`.
    fn decode_frames(&mut self) -> McapResult<()> {
        while let Some(len) = frame_length(&self.input)? {
            let frame: Vec<u8> = self.input.drain(..len).collect();
            if is_skippable(&frame) {
                continue;
            }
            let before = self.output.len();
            lz4_flex::frame::FrameDecoder::new(frame.as_slice())
                .read_to_end(&mut self.output)
                .map_err(|e| {
                    self.output.truncate(before);
                    McapError::DecompressionError(format!("lz4: {e}"))
                })?;
        }
        Ok(())
    }
}

impl Decompressor for Lz4Decoder {
    fn next_read_size(&self) -> usize {
        0
    }

    fn decompress(&mut self, src: &[u8], dst: &mut [u8]) -> McapResult<DecompressResult> {
        self.input.extend_from_slice(src);
        if self.output_at == self.output.len() {
            self.output.clear();
            self.output_at = 0;
            self.decode_frames()?;
        }
        let n = dst.len().min(self.output.len() - self.output_at);
        dst[..n].copy_from_slice(&self.output[self.output_at..self.output_at + n]);
        self.output_at += n;
        Ok(DecompressResult {
            consumed: src.len(),
            wrote: n,
        })
    }

    fn reset(&mut self) -> McapResult<()> {
        *self = Lz4Decoder::default();
        Ok(())
    }

    fn name(&self) -> &'static str {
        "lz4"
    }
}

fn read_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)
        .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]))
}

fn is_skippable(frame: &[u8]) -> bool {
    read_u32(frame, 0).is_some_and(|m| m & 0xFFFF_FFF0 == 0x184D_2A50)
}

/// The length of the frame at the front of `b` when all of it is there, `None` when more
/// bytes are needed, an error when it is not an LZ4 frame.
fn frame_length(b: &[u8]) -> McapResult<Option<usize>> {
    let Some(magic) = read_u32(b, 0) else {
        return Ok(None);
    };
    if magic & 0xFFFF_FFF0 == 0x184D_2A50 {
        return Ok(read_u32(b, 4)
            .map(|n| 8 + n as usize)
            .filter(|&n| n <= b.len()));
    }
    if magic != FRAME_MAGIC {
        return Err(McapError::DecompressionError(format!(
            "lz4: expected a frame magic number 0x184D2204, found {magic:#010x}"
        )));
    }
    let Some(&flags) = b.get(4) else {
        return Ok(None);
    };
    let block_checksums = flags & 0x10 != 0;
    let content_size = flags & 0x08 != 0;
    let content_checksum = flags & 0x04 != 0;
    let dictionary = flags & 0x01 != 0;
    // Magic, FLG, BD, optional content size and dictionary id, header checksum.
    let mut at = 4 + 2 + if content_size { 8 } else { 0 } + if dictionary { 4 } else { 0 } + 1;
    loop {
        let Some(word) = read_u32(b, at) else {
            return Ok(None);
        };
        at += 4;
        if word == 0 {
            break;
        }
        at += (word & 0x7FFF_FFFF) as usize + if block_checksums { 4 } else { 0 };
    }
    if content_checksum {
        at += 4;
    }
    Ok((at <= b.len()).then_some(at))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn frame(data: &[u8]) -> Vec<u8> {
        let mut enc = lz4_flex::frame::FrameEncoder::new(Vec::new());
        enc.write_all(data).unwrap();
        enc.finish().unwrap()
    }

    #[test]
    fn frames_fed_in_pieces_come_out_whole() {
        let a: Vec<u8> = (0..200_000u32).map(|i| (i * 7 % 251) as u8).collect();
        let b: Vec<u8> = b"a second frame in the same chunk".repeat(100);
        let mut chunk = frame(&a);
        // A skippable frame between them is passed over.
        chunk.extend_from_slice(&0x184D_2A51u32.to_le_bytes());
        chunk.extend_from_slice(&3u32.to_le_bytes());
        chunk.extend_from_slice(b"xyz");
        chunk.extend(frame(&b));
        let want: Vec<u8> = a.iter().chain(&b).copied().collect();
        for piece in [1usize, 7, 4096, chunk.len()] {
            let mut d = Lz4Decoder::new();
            let mut out = Vec::new();
            let mut buf = vec![0u8; 1000];
            let mut fed = 0;
            while out.len() < want.len() {
                let src = &chunk[fed..(fed + piece).min(chunk.len())];
                let r = d.decompress(src, &mut buf).unwrap();
                fed += r.consumed;
                out.extend_from_slice(&buf[..r.wrote]);
                assert!(r.consumed > 0 || r.wrote > 0, "progress");
            }
            assert_eq!(out, want, "pieces of {piece} bytes");
            d.reset().unwrap();
        }
    }

    #[test]
    fn bad_bytes_are_an_error_not_a_panic() {
        let mut d = Lz4Decoder::new();
        let mut buf = [0u8; 16];
        let e = d.decompress(b"not lz4 at all", &mut buf).unwrap_err();
        assert!(e.to_string().contains("magic"), "{e}");
        // A frame whose header checksum is wrong.
        let mut f = frame(b"hello hello hello hello");
        f[6] ^= 0xFF;
        let mut d = Lz4Decoder::new();
        assert!(d.decompress(&f, &mut buf).is_err());
    }
}
