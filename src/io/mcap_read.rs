//! The guarded MCAP reader under `mcap:` sources: the `mcap` crate's
//! sans-io reader fed from a file, with the checks external data needs that
//! the crate (0.26) does not make (docs/io.md, "What a garbled file can do").

use std::fs::File;
use std::path::Path;

use crate::error::{Error, Result};

/// The largest MCAP record read (a 4096 x 4096 RGB image is 48 MiB), and at
/// most 64 times the file's size plus 1 MiB (a chunk's records decompressed):
/// a garbled length in a small file cannot make the reader allocate more.
const MAX_RECORD: usize = 256 << 20;

/// An MCAP file's messages, streaming, through the `mcap` crate's
/// sans-io reader. Two guards the crate does not give: a read request is met
/// with at most the bytes the file has left (the reader sizes its buffer by
/// the request), and a schema or channel record's string and map lengths
/// are checked against the record before the crate parses it (its parser
/// reserves a claimed length first: a garbled one could ask for 4 GiB);
/// chunks are read here, not by the crate (`chunk_records`). The summary
/// section is not parsed: reading ends at the data end record.
pub struct Messages {
    reader: mcap::sans_io::LinearReader,
    channels: mcap::read::ChannelAccumulator<'static>,
    file: File,
    left: u64,
    /// The records of the chunk in hand (decompressed), and where in them.
    chunk: Vec<u8>,
    at: usize,
    /// The largest record or decompressed chunk accepted.
    limit: usize,
}

/// Do the length-prefixed fields of a schema (id, name, encoding, data) or
/// channel (id, schema id, topic, encoding, metadata map) record fit in it?
fn fields_fit(opcode: u8, body: &[u8]) -> bool {
    let mut pos: usize = if opcode == mcap::records::op::SCHEMA { 2 } else { 4 };
    let field = |pos: &mut usize, end: usize| -> Option<(usize, usize)> {
        let len = u32::from_le_bytes(body.get(*pos..*pos + 4)?.try_into().ok()?) as usize;
        let start = *pos + 4;
        let stop = start.checked_add(len).filter(|&e| e <= end)?;
        *pos = stop;
        Some((start, stop))
    };
    let n = body.len();
    if field(&mut pos, n).is_none() || field(&mut pos, n).is_none() {
        return false;
    }
    let Some((start, stop)) = field(&mut pos, n) else {
        return false;
    };
    if opcode == mcap::records::op::CHANNEL {
        // The metadata map: key and value strings, each inside the map.
        let mut p = start;
        while p < stop {
            if field(&mut p, stop).is_none() || field(&mut p, stop).is_none() {
                return false;
            }
        }
    }
    true
}

/// A chunk record's records, decompressed (none, zstd, lz4), its sizes
/// checked against the chunk and `limit` first. The crate's own chunk
/// reader panics on some garbled chunks (an inner record overrunning the
/// chunk underflows a length, `linear_reader.rs:745` in 0.26), so chunks
/// are taken whole and read here.
fn chunk_records(body: &[u8], limit: usize) -> mcap::McapResult<Vec<u8>> {
    use mcap::McapError;
    let eoc = || McapError::UnexpectedEoc;
    let u64_at = |p: usize| -> mcap::McapResult<u64> {
        let b: [u8; 8] = body.get(p..p + 8).ok_or_else(eoc)?.try_into().map_err(|_| eoc())?;
        Ok(u64::from_le_bytes(b))
    };
    // start and end times (16 bytes), uncompressed size, CRC, compression, size, records.
    let uncompressed = u64_at(16)?;
    let b: [u8; 4] = body.get(28..32).ok_or_else(eoc)?.try_into().map_err(|_| eoc())?;
    let name_end = 32usize.checked_add(u32::from_le_bytes(b) as usize).ok_or_else(eoc)?;
    let compression = std::str::from_utf8(body.get(32..name_end).ok_or_else(eoc)?).map_err(|_| eoc())?;
    let size = u64_at(name_end)?;
    let start = name_end + 8;
    let data = usize::try_from(size)
        .ok()
        .and_then(|n| start.checked_add(n))
        .and_then(|end| body.get(start..end))
        .ok_or(McapError::BadChunkLength {
            header: size,
            available: body.len().saturating_sub(start) as u64,
        })?;
    if uncompressed > limit as u64 {
        return Err(McapError::ChunkTooLarge(uncompressed));
    }
    let out = match compression {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, uncompressed as usize)
            .map_err(|e| McapError::DecompressionError(e.to_string()))?,
        "lz4" => {
            use std::io::Read;
            let mut out = Vec::new();
            lz4::Decoder::new(data)
                .map_err(|e| McapError::DecompressionError(e.to_string()))?
                .take(uncompressed + 1)
                .read_to_end(&mut out)
                .map_err(|e| McapError::DecompressionError(e.to_string()))?;
            out
        }
        other => return Err(McapError::UnsupportedCompression(other.to_string())),
    };
    if out.len() as u64 != uncompressed {
        return Err(McapError::DecompressionError(format!(
            "the chunk decompressed to {} bytes, its header says {uncompressed}",
            out.len()
        )));
    }
    Ok(out)
}

impl Messages {
    fn next(&mut self) -> Option<mcap::McapResult<mcap::Message<'static>>> {
        use mcap::records::op;
        use mcap::sans_io::LinearReadEvent;
        use std::io::Read;
        loop {
            // The records of the chunk in hand first, each inside it.
            while self.at < self.chunk.len() {
                let rest = &self.chunk[self.at..];
                let head: Option<(u8, usize)> = rest.get(..9).and_then(|h| {
                    let len = u64::from_le_bytes(h[1..9].try_into().ok()?);
                    Some((h[0], usize::try_from(len).ok()?))
                });
                let Some((opcode, end)) = head.and_then(|(op, len)| {
                    let end = self.at.checked_add(9)?.checked_add(len)?;
                    (end <= self.chunk.len()).then_some((op, end))
                }) else {
                    return Some(Err(mcap::McapError::UnexpectedEoc));
                };
                let body = &self.chunk[self.at + 9..end];
                self.at = end;
                match record(&mut self.channels, opcode, body) {
                    Ok(Some(m)) => return Some(Ok(m)),
                    Ok(None) => {}
                    Err(e) => return Some(Err(e)),
                }
            }
            let event = match self.reader.next_event()? {
                Ok(e) => e,
                Err(e) => return Some(Err(e)),
            };
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(need) => {
                    let n = (need as u64).min(self.left).min(1 << 20) as usize;
                    let buf = self.reader.insert(n);
                    let got = loop {
                        match self.file.read(buf) {
                            Ok(k) => break k,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => return Some(Err(e.into())),
                        }
                    };
                    self.left = self.left.saturating_sub(got as u64);
                    self.reader.notify_read(got);
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            match opcode {
                op::DATA_END => return None,
                op::CHUNK => match chunk_records(data, self.limit) {
                    Ok(records) => {
                        self.chunk = records;
                        self.at = 0;
                    }
                    Err(e) => return Some(Err(e)),
                },
                _ => match record(&mut self.channels, opcode, data) {
                    Ok(Some(m)) => return Some(Ok(m)),
                    Ok(None) => {}
                    Err(e) => return Some(Err(e)),
                },
            }
        }
    }
}

/// Take in one record: a schema or a channel is remembered in `channels`, a
/// message returned (its data copied once, out of the reader's buffer),
/// anything else (indexes, attachments, metadata) passed over.
fn record(
    channels: &mut mcap::read::ChannelAccumulator<'static>,
    opcode: u8,
    data: &[u8],
) -> mcap::McapResult<Option<mcap::Message<'static>>> {
    use mcap::records::{op, Record};
    if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
        return Ok(None);
    }
    if opcode != op::MESSAGE && !fields_fit(opcode, data) {
        return Err(mcap::McapError::UnexpectedEoc);
    }
    match mcap::parse_record(opcode, data)? {
        Record::Schema { header, data } => channels.add_schema(header, std::borrow::Cow::Owned(data.into_owned()))?,
        Record::Channel(c) => channels.add_channel(c)?,
        Record::Message { header, data } => {
            let channel = channels
                .get(header.channel_id)
                .ok_or(mcap::McapError::UnknownChannel(header.sequence, header.channel_id))?;
            return Ok(Some(mcap::Message {
                channel,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: std::borrow::Cow::Owned(data.into_owned()),
            }));
        }
        _ => {}
    }
    Ok(None)
}

pub fn open_reader(path: &Path) -> Result<Messages> {
    let f = File::open(path).map_err(|e| Error::io(path, e))?;
    let len = f.metadata().map_err(|e| Error::io(path, e))?.len();
    let limit = (len.saturating_mul(64).saturating_add(1 << 20)).min(MAX_RECORD as u64) as usize;
    // Chunks come whole, to be read here (`chunk_records`).
    let opts = mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(limit)
        .with_emit_chunks(true);
    Ok(Messages {
        reader: mcap::sans_io::LinearReader::new_with_options(opts),
        channels: Default::default(),
        file: f,
        left: len,
        chunk: Vec::new(),
        at: 0,
        limit,
    })
}

pub fn mcap_err(path: &Path, e: mcap::McapError) -> Error {
    Error::format(path, format!("MCAP: {e}"))
}

/// The reader's next message. Should the `mcap` crate still panic on some
/// garbled input (chunks no longer pass through its chunk reader, where it
/// did), the panic is caught and reported as the file's corruption, and the
/// reader is not used again.
pub fn next_message(reader: &mut Messages, path: &Path) -> Result<Option<mcap::Message<'static>>> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| reader.next())) {
        Ok(None) => Ok(None),
        Ok(Some(m)) => m.map(Some).map_err(|e| mcap_err(path, e)),
        Err(_) => Err(Error::format(path, "MCAP: a corrupt chunk (the reader gave up on it)")),
    }
}

/// Every message that reads, then the error that ended the reading, if any.
pub fn messages(path: &Path) -> Result<impl Iterator<Item = Result<mcap::Message<'static>>>> {
    let mut r = open_reader(path)?;
    let p = path.to_path_buf();
    let mut done = false;
    Ok(std::iter::from_fn(move || {
        if done {
            return None;
        }
        match next_message(&mut r, &p) {
            Ok(Some(m)) => Some(Ok(m)),
            Ok(None) => {
                done = true;
                None
            }
            Err(e) => {
                done = true;
                Some(Err(e))
            }
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file of `n` messages on one channel, chunks compressed as asked.
    fn file(dir: &Path, compression: Option<mcap::Compression>, n: u8) -> std::path::PathBuf {
        let path = dir.join(format!("{compression:?}.mcap"));
        let f = std::io::BufWriter::new(File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(64))
            .create(f)
            .unwrap();
        let s = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            .unwrap();
        let c = w.add_channel(s, "/t", "cdr", &Default::default()).unwrap();
        for k in 0..n {
            let header = mcap::records::MessageHeader {
                channel_id: c,
                sequence: k as u32,
                log_time: k as u64,
                publish_time: k as u64,
            };
            w.write_to_known_channel(&header, &[k; 40]).unwrap();
        }
        w.finish().unwrap();
        path
    }

    #[test]
    fn chunks_of_every_compression_read_in_order() {
        let dir = tempfile::tempdir().unwrap();
        for c in [None, Some(mcap::Compression::Zstd), Some(mcap::Compression::Lz4)] {
            let p = file(dir.path(), c, 10);
            let got: Vec<(u64, u8)> = messages(&p)
                .unwrap()
                .map(|m| {
                    let m = m.unwrap();
                    assert_eq!(m.channel.topic, "/t");
                    (m.log_time, m.data[0])
                })
                .collect();
            assert_eq!(got, (0..10).map(|k| (k as u64, k)).collect::<Vec<_>>(), "{c:?}");
        }
    }

    #[test]
    fn a_chunk_that_lies_about_its_size_is_an_error() {
        // uncompressed size 1000 but 3 bytes of records; an unknown compression.
        let mut body = vec![0u8; 16];
        body.extend(1000u64.to_le_bytes());
        body.extend(0u32.to_le_bytes());
        body.extend(0u32.to_le_bytes());
        body.extend(3u64.to_le_bytes());
        body.extend([1, 2, 3]);
        assert!(chunk_records(&body, 1 << 20).is_err());
        assert!(matches!(
            chunk_records(&body, 100),
            Err(mcap::McapError::ChunkTooLarge(1000))
        ));
        let mut odd = vec![0u8; 16];
        odd.extend(3u64.to_le_bytes());
        odd.extend(0u32.to_le_bytes());
        odd.extend(3u32.to_le_bytes());
        odd.extend(b"xyz");
        odd.extend(3u64.to_le_bytes());
        odd.extend([1, 2, 3]);
        assert!(matches!(
            chunk_records(&odd, 1 << 20),
            Err(mcap::McapError::UnsupportedCompression(_))
        ));
        odd.truncate(odd.len() - 1);
        assert!(chunk_records(&odd, 1 << 20).is_err());
    }
}
