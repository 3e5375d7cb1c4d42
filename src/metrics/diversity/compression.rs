//! `compression_ratio` of the `diversity` package: bytes of
//! `' '.join(items)` (UTF-8) over bytes of the file the package writes.
//!
//! * gzip: the package writes `gzip.compress(text)` (level 9) into a
//!   `GzipFile` (level 9, header name `compressed`), so the text is gzipped
//!   twice; both deflate streams here go through `flate2` on its C zlib
//!   backend (`libz-sys`, which links the system zlib when pkg-config
//!   finds it: zlib 1.2.13 here, the peer's own), window 15, memory level
//!   8, as Python's zlib, with mtime 0 in both headers (the package's
//!   current time only changes 4 header bytes, not the size).
//! * xz: `lzma.open(.., 'wb')` defaults — preset 6, CRC64 — through the
//!   `liblzma` crate (its bundled liblzma, built statically).
//!
//! Sizes depend on the deflate and LZMA builds, which is why parity allows
//! ±0.02; with these builds the byte counts equal the peer's on every
//! shared corpus (`tests/diversity.rs`).

use std::io::Write;

use flate2::write::{DeflateEncoder, GzEncoder};
use flate2::{Compression, GzBuilder};

use crate::metrics::extended::Val;

/// The text the package compresses: the items joined by one space.
pub fn joined(items: &[&str]) -> String {
    items.join(" ")
}

/// The bytes of `gzip.compress(text, compresslevel=9)`: a plain 10-byte
/// header (mtime 0, XFL 2, OS 255), raw deflate, CRC32 and size.
pub fn gzip_compress(text: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len() / 2 + 32);
    out.extend_from_slice(&[0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 2, 255]);
    let mut enc = DeflateEncoder::new(out, Compression::new(9));
    enc.write_all(text).expect("writing to memory");
    let mut out = enc.finish().expect("writing to memory");
    let mut crc = flate2::Crc::new();
    crc.update(text);
    out.extend_from_slice(&crc.sum().to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out
}

/// The size of the file the package writes for `algorithm='gzip'`:
/// [`gzip_compress`] of the text, written through a level-9 `GzipFile`
/// whose header carries the name `compressed`.
pub fn gzip_file_size(text: &[u8]) -> usize {
    let inner = gzip_compress(text);
    let mut enc: GzEncoder<Vec<u8>> = GzBuilder::new()
        .filename("compressed")
        .mtime(0)
        .operating_system(255)
        .write(Vec::with_capacity(inner.len() + 64), Compression::new(9));
    enc.write_all(&inner).expect("writing to memory");
    enc.finish().expect("writing to memory").len()
}

/// The size of the file the package writes for `algorithm='xz'`.
pub fn xz_file_size(text: &[u8]) -> usize {
    let mut enc = liblzma::write::XzEncoder::new(Vec::with_capacity(text.len() / 3 + 64), 6);
    enc.write_all(text).expect("writing to memory");
    enc.finish().expect("writing to memory").len()
}

fn ratio(items: &[&str], size: fn(&[u8]) -> usize) -> Val {
    if items.is_empty() {
        return Val::Undefined("empty corpus".into());
    }
    let text = joined(items);
    Val::float(text.len() as f64 / size(text.as_bytes()) as f64)
}

/// `compression_ratio(items, 'gzip')`, unrounded.
pub fn gzip_ratio(items: &[&str]) -> Val {
    ratio(items, gzip_file_size)
}

/// `compression_ratio(items, 'xz')`, unrounded.
pub fn xz_ratio(items: &[&str]) -> Val {
    ratio(items, xz_file_size)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn gzip_twice_round_trips_and_names_the_outer_file() {
        let text = b"pick up the red block and put it on the blue block ".repeat(50);
        let inner = gzip_compress(&text);
        let mut back = Vec::new();
        flate2::read::GzDecoder::new(&inner[..])
            .read_to_end(&mut back)
            .unwrap();
        assert_eq!(back, text);
        // outer header: 10 bytes + "compressed\0" + deflate + 8
        let mut enc = GzBuilder::new()
            .filename("compressed")
            .mtime(0)
            .operating_system(255)
            .write(Vec::new(), Compression::new(9));
        enc.write_all(&inner).unwrap();
        let outer = enc.finish().unwrap();
        assert_eq!(outer.len(), gzip_file_size(&text));
        assert_eq!(&outer[..4], &[0x1f, 0x8b, 8, 8]);
        assert_eq!(outer[8], 2);
        assert_eq!(&outer[10..21], b"compressed\0");
        let mut d = flate2::read::GzDecoder::new(&outer[..]);
        let mut twice = Vec::new();
        d.read_to_end(&mut twice).unwrap();
        assert_eq!(twice, inner);
    }

    #[test]
    fn xz_is_a_valid_stream() {
        let text = b"move the green star next to the yellow heart ".repeat(40);
        let mut enc = liblzma::write::XzEncoder::new(Vec::new(), 6);
        enc.write_all(&text).unwrap();
        let out = enc.finish().unwrap();
        assert_eq!(out.len(), xz_file_size(&text));
        let mut back = Vec::new();
        liblzma::read::XzDecoder::new(&out[..])
            .read_to_end(&mut back)
            .unwrap();
        assert_eq!(back, text);
        assert!(matches!(xz_ratio(&[]), Val::Undefined(_)));
    }
}
