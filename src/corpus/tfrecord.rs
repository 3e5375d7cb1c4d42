//! TFRecord shards of RLDS / TFDS datasets (RT-1, Bridge, Language-Table,
//! RoboVQA): length-delimited records with masked CRC-32C checks, each a
//! `tf.train.Example` decoded with prost. FIELD names the string feature
//! (`steps/language_instruction`, `steps/observation/natural_language_instruction`,
//! ...); an episode stores one value per step, and by default the episode is
//! one item (its first non-empty value); `--per step` keeps every step.
//! Records are streamed one at a time, so memory stays bounded whatever the
//! shard size.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use crate::corpus::{bad, emit, open_text, BytesRead, Per, ReadOptions, ReadReport, Sink};
use crate::error::{Error, Location, Result};

/// `tf.train.Example`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Example {
    /// The features.
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

/// `tf.train.Features`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Features {
    /// Feature by key.
    #[prost(map = "string, message", tag = "1")]
    pub feature: HashMap<String, Feature>,
}

/// `tf.train.Feature`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Feature {
    /// One of the three list kinds.
    #[prost(oneof = "Kind", tags = "1, 2, 3")]
    pub kind: Option<Kind>,
}

/// The value lists of a feature.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Kind {
    /// Bytes (strings).
    #[prost(message, tag = "1")]
    BytesList(BytesList),
    /// Floats.
    #[prost(message, tag = "2")]
    FloatList(FloatList),
    /// Integers.
    #[prost(message, tag = "3")]
    Int64List(Int64List),
}

/// `tf.train.BytesList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BytesList {
    /// Values.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

/// `tf.train.FloatList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatList {
    /// Values.
    #[prost(float, repeated, tag = "1")]
    pub value: Vec<f32>,
}

/// `tf.train.Int64List`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Int64List {
    /// Values.
    #[prost(int64, repeated, tag = "1")]
    pub value: Vec<i64>,
}

/// String features tried, in order, when no FIELD is given.
pub const KNOWN_KEYS: &[&str] = &[
    "steps/language_instruction",
    "steps/observation/natural_language_instruction",
    "steps/observation/instruction",
    "steps/language_instruction_2",
    "episode_metadata/language_instruction",
    "instruction",
    "text",
];

/// TFRecord's masked CRC-32C.
pub fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c::crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// What [`next_record`] found.
enum Next {
    /// A record is in the buffer.
    Record,
    /// A well-framed record longer than the limit was skipped.
    TooLong(u64),
    /// Clean end of file.
    End,
}

/// Read one record into `buf`.
fn next_record<R: Read>(r: &mut R, buf: &mut Vec<u8>, max: usize, loc: &Location) -> Result<Next> {
    let mut head = [0u8; 12];
    let mut got = 0;
    while got < 12 {
        let n = r
            .read(&mut head[got..])
            .map_err(|e| Error::input(loc.clone(), format!("cannot read: {e}")))?;
        if n == 0 {
            if got == 0 {
                return Ok(Next::End);
            }
            return Err(Error::input(loc.clone(), "truncated record header"));
        }
        got += n;
    }
    let len_bytes = &head[..8];
    let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
    let crc = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
    if masked_crc(len_bytes) != crc {
        return Err(Error::input(
            loc.clone(),
            "CRC mismatch in the record length (corrupt or not a TFRecord file)",
        ));
    }
    let Some(total) = len.checked_add(4) else {
        return Err(Error::input(loc.clone(), "impossible record length"));
    };
    if len > max as u64 {
        // the framing is intact: step over the record so the next one can be read
        let skipped = std::io::copy(&mut r.take(total), &mut std::io::sink())
            .map_err(|e| Error::input(loc.clone(), format!("cannot read: {e}")))?;
        if skipped < total {
            return Err(Error::input(loc.clone(), "truncated record"));
        }
        return Ok(Next::TooLong(len));
    }
    buf.clear();
    let read = r
        .take(total)
        .read_to_end(buf)
        .map_err(|e| Error::input(loc.clone(), format!("cannot read: {e}")))?;
    if (read as u64) < total {
        return Err(Error::input(loc.clone(), "truncated record"));
    }
    let data_crc = u32::from_le_bytes(buf[len as usize..].try_into().expect("4 bytes"));
    buf.truncate(len as usize);
    if masked_crc(buf) != data_crc {
        return Err(Error::input(
            loc.clone(),
            "CRC mismatch in the record data (corrupt shard)",
        ));
    }
    Ok(Next::Record)
}

fn strings(f: &Feature) -> Option<&[Vec<u8>]> {
    match &f.kind {
        Some(Kind::BytesList(b)) => Some(&b.value),
        _ => None,
    }
}

/// Read one TFRecord shard.
pub fn read(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let base = Location::file(path).with_field(field);
    let mut r = open_text(path, counter)?;
    let mut buf = Vec::new();
    let mut rec = 0u64;
    let mut key: Option<String> = field.map(str::to_string);
    loop {
        let loc = base.at_record(rec + 1);
        // a framing error leaves the stream unaligned: it stops the read
        match next_record(&mut r, &mut buf, opts.max_record_bytes, &loc)? {
            Next::End => break,
            Next::Record => rec += 1,
            Next::TooLong(len) => {
                rec += 1;
                let msg = format!("record of {len} bytes is longer than the limit of {} bytes (--max-record-bytes)", opts.max_record_bytes);
                bad(report, opts, Error::input(loc, msg))?;
                continue;
            }
        }
        let ex = match <Example as prost::Message>::decode(buf.as_slice()) {
            Ok(ex) => ex,
            Err(e) => {
                bad(
                    report,
                    opts,
                    Error::input(loc, format!("not a tf.train.Example: {e}")),
                )?;
                continue;
            }
        };
        let feats = ex.features.map(|f| f.feature).unwrap_or_default();
        if key.is_none() {
            key = KNOWN_KEYS
                .iter()
                .find(|k| feats.get(**k).and_then(strings).is_some())
                .map(|k| k.to_string());
        }
        let Some(k) = key.as_deref() else {
            let mut names: Vec<&str> = feats
                .iter()
                .filter(|(_, f)| strings(f).is_some())
                .map(|(k, _)| k.as_str())
                .collect();
            names.sort_unstable();
            let e = Error::input(
                loc,
                format!(
                    "no known instruction feature; name one as PATH#KEY (string features: {})",
                    names.join(", ")
                ),
            );
            bad(report, opts, e)?;
            continue;
        };
        let Some(values) = feats.get(k).and_then(strings) else {
            let mut names: Vec<&str> = feats.keys().map(String::as_str).collect();
            names.sort_unstable();
            bad(
                report,
                opts,
                Error::input(
                    loc.with_field(Some(k)),
                    format!("no string feature `{k}` (features: {})", names.join(", ")),
                ),
            )?;
            continue;
        };
        let mut texts = Vec::with_capacity(values.len());
        for v in values {
            match std::str::from_utf8(v) {
                Ok(t) => texts.push(t),
                Err(e) => bad(
                    report,
                    opts,
                    Error::input(
                        loc.with_field(Some(k)),
                        format!("invalid UTF-8 at byte {}", e.valid_up_to() + 1),
                    ),
                )?,
            }
        }
        match opts.per {
            Per::Step => {
                for t in texts {
                    emit(sink, report, t)?;
                }
            }
            Per::Episode => {
                if let Some(t) = texts.into_iter().find(|t| !t.trim().is_empty()) {
                    emit(sink, report, t)?;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_crc_matches_tensorflow() {
        // crc32c("") = 0 -> masked constant; crc32c("a") = 0xc1d04330
        assert_eq!(masked_crc(b""), 0xa282_ead8);
        let c: u32 = 0xc1d0_4330;
        assert_eq!(
            masked_crc(b"a"),
            c.rotate_right(15).wrapping_add(0xa282_ead8)
        );
    }
}
