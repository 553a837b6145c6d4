//! The boundary log: every sample that crossed the hardware boundary (PSD frames and
//! encoder frames out of the hardware, valve and servo commands into it), in order, as
//! written by the plant and played back by the replay source.
//!
//! Format: the 8-byte magic `FLOATBL2`, then records `kind: u8, len: u32 LE, payload,
//! crc: u32 LE`, where the payload is the `#[repr(C)]` wire type's bytes (every wire type
//! is plain data with explicit padding, pinned by a size test) and `crc` the CRC-32 (IEEE)
//! of kind, length and payload. The send time `stamp.sent_ns` is zeroed in the log, so
//! that two lockstep runs of the same scenario and seed give identical files. Reading
//! checks every kind, length and checksum: arbitrary or damaged bytes give an error
//! naming the record and its offset, never a panic.

use std::io::{Read, Write};

use crate::wire::{EncoderFrame, PsdFrame, ServoCommand, ValveCommand};

/// File magic.
pub const MAGIC: &[u8; 8] = b"FLOATBL2";

/// One record of the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    /// A raw PSD frame.
    Psd(PsdFrame),
    /// An encoder frame.
    Encoders(EncoderFrame),
    /// Valve timings.
    Valves(ValveCommand),
    /// Servo commands.
    Servos(ServoCommand),
}

impl Record {
    fn kind(&self) -> u8 {
        match self {
            Record::Psd(_) => 1,
            Record::Encoders(_) => 2,
            Record::Valves(_) => 3,
            Record::Servos(_) => 4,
        }
    }

    /// The tick the record belongs to.
    pub fn tick(&self) -> u64 {
        match self {
            Record::Psd(x) => x.stamp.tick,
            Record::Encoders(x) => x.stamp.tick,
            Record::Valves(x) => x.stamp.tick,
            Record::Servos(x) => x.stamp.tick,
        }
    }
}

// The wire types are `bytemuck::Pod` (repr(C), no padding, any bit pattern: checked when
// they compile), so they are written and read as their bytes.
use bytemuck::{bytes_of, Pod};

fn from_bytes<T: Pod>(b: &[u8]) -> Option<T> {
    bytemuck::try_pod_read_unaligned(b).ok()
}

/// Writes a boundary log.
pub struct LogWriter<W: Write> {
    out: W,
}

impl<W: Write> LogWriter<W> {
    /// Starts a log (writes the magic).
    pub fn new(mut out: W) -> std::io::Result<Self> {
        out.write_all(MAGIC)?;
        Ok(Self { out })
    }

    /// Continues a log whose magic (and records) are already in `out` (a restarted
    /// recorder appending to the run's log).
    pub fn appending(out: W) -> Self {
        Self { out }
    }

    /// Appends a record (with `sent_ns` zeroed).
    pub fn write(&mut self, r: &Record) -> std::io::Result<()> {
        let mut r = *r;
        match &mut r {
            Record::Psd(x) => x.stamp.sent_ns = 0,
            Record::Encoders(x) => x.stamp.sent_ns = 0,
            Record::Valves(x) => x.stamp.sent_ns = 0,
            Record::Servos(x) => x.stamp.sent_ns = 0,
        }
        let payload = match &r {
            Record::Psd(x) => bytes_of(x),
            Record::Encoders(x) => bytes_of(x),
            Record::Valves(x) => bytes_of(x),
            Record::Servos(x) => bytes_of(x),
        };
        let head = {
            let mut h = [0u8; 5];
            h[0] = r.kind();
            h[1..].copy_from_slice(&(payload.len() as u32).to_le_bytes());
            h
        };
        let mut crc = crc32fast::Hasher::new();
        crc.update(&head);
        crc.update(payload);
        self.out.write_all(&head)?;
        self.out.write_all(payload)?;
        self.out.write_all(&crc.finalize().to_le_bytes())
    }

    /// Flushes the underlying writer.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Why a log cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LogError {
    /// Not a boundary log.
    #[error("not a boundary log (bad magic)")]
    BadMagic,
    /// A record of unknown kind or wrong length.
    #[error("corrupt record {index} at byte {offset}: {what}")]
    Corrupt {
        /// Record number.
        index: usize,
        /// Byte offset.
        offset: usize,
        /// What is wrong.
        what: String,
    },
    /// The file could not be read.
    #[error("{0}")]
    Io(String),
}

/// Truncates the log at `path` after its last whole, valid record (a record torn or
/// damaged by a kill of its writer, and anything after it, is cut), so a restarted
/// writer appends to a log that parses. Streams the file; returns the bytes cut.
pub fn repair(path: &std::path::Path) -> std::io::Result<u64> {
    use std::io::{BufReader, Read};
    let f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let len = f.metadata()?.len();
    let mut r = BufReader::with_capacity(64 * 1024, &f);
    let mut magic = [0u8; 8];
    if len < MAGIC.len() as u64 || r.read_exact(&mut magic).is_err() || magic != *MAGIC {
        // Not even the magic: start the log again.
        f.set_len(0)?;
        return Ok(len);
    }
    let mut good = MAGIC.len() as u64;
    let mut buf = Vec::new();
    loop {
        let mut head = [0u8; 5];
        if r.read_exact(&mut head).is_err() {
            break;
        }
        let n = u32::from_le_bytes([head[1], head[2], head[3], head[4]]) as usize;
        if !(1..=4).contains(&head[0]) || n > 4096 {
            break;
        }
        buf.resize(n + 4, 0);
        if r.read_exact(&mut buf).is_err() {
            break;
        }
        let mut crc = crc32fast::Hasher::new();
        crc.update(&head);
        crc.update(&buf[..n]);
        if crc.finalize().to_le_bytes() != buf[n..] {
            break;
        }
        good += 5 + n as u64 + 4;
    }
    drop(r);
    if good < len {
        f.set_len(good)?;
    }
    Ok(len - good)
}

/// Parses a whole log from bytes.
pub fn parse(bytes: &[u8]) -> Result<Vec<Record>, LogError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(LogError::BadMagic);
    }
    let mut out = Vec::new();
    let mut i = MAGIC.len();
    while i < bytes.len() {
        let index = out.len();
        let corrupt = |what: &str| LogError::Corrupt {
            index,
            offset: i,
            what: what.to_string(),
        };
        if bytes.len() - i < 5 {
            return Err(corrupt("truncated header"));
        }
        let kind = bytes[i];
        let len =
            u32::from_le_bytes([bytes[i + 1], bytes[i + 2], bytes[i + 3], bytes[i + 4]]) as usize;
        let start = i + 5;
        if bytes.len() - start < len.saturating_add(4) {
            return Err(corrupt("truncated payload"));
        }
        let p = &bytes[start..start + len];
        let want = u32::from_le_bytes(
            bytes[start + len..start + len + 4]
                .try_into()
                .unwrap_or_default(),
        );
        if crc32fast::hash(&bytes[i..start + len]) != want {
            return Err(corrupt("checksum mismatch"));
        }
        let rec = match kind {
            1 => from_bytes::<PsdFrame>(p).map(Record::Psd),
            2 => from_bytes::<EncoderFrame>(p).map(Record::Encoders),
            3 => from_bytes::<ValveCommand>(p).map(Record::Valves),
            4 => from_bytes::<ServoCommand>(p).map(Record::Servos),
            k => return Err(corrupt(&format!("unknown kind {k}"))),
        }
        .ok_or_else(|| corrupt(&format!("length {len} does not match kind {kind}")))?;
        out.push(rec);
        i = start + len + 4;
    }
    Ok(out)
}

/// Reads a whole log file.
pub fn read(path: &std::path::Path) -> Result<Vec<Record>, LogError> {
    let mut b = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut b))
        .map_err(|e| LogError::Io(format!("{}: {e}", path.display())))?;
    parse(&b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn records_round_trip_with_send_times_zeroed() {
        let mut v = Vec::new();
        let mut w = LogWriter::new(&mut v).unwrap();
        let mut p = PsdFrame::default();
        p.stamp.tick = 7;
        p.stamp.sent_ns = 99;
        p.volts[2] = [1.0, 2.0, 3.0, 4.0];
        p.seen = 5;
        let mut c = ValveCommand::default();
        c.on_ns[3] = 1234;
        w.write(&Record::Psd(p)).unwrap();
        w.write(&Record::Valves(c)).unwrap();
        let back = parse(&v).unwrap();
        p.stamp.sent_ns = 0;
        assert_eq!(back, vec![Record::Psd(p), Record::Valves(c)]);
    }

    #[test]
    fn repair_cuts_a_torn_tail_at_every_length_and_keeps_every_whole_record() {
        let mut v = Vec::new();
        let mut w = LogWriter::new(&mut v).unwrap();
        let mut ends = vec![MAGIC.len()];
        for t in 0..3 {
            let mut e = EncoderFrame::default();
            e.stamp.tick = t;
            w.write(&Record::Encoders(e)).unwrap();
            let mut c = ValveCommand::default();
            c.stamp.tick = t;
            w.write(&Record::Valves(c)).unwrap();
        }
        let full = parse(&v).unwrap();
        let mut at = MAGIC.len();
        for r in &full {
            let n = match r {
                Record::Encoders(x) => bytes_of(x).len(),
                Record::Valves(x) => bytes_of(x).len(),
                _ => unreachable!(),
            };
            at += 5 + n + 4;
            ends.push(at);
        }
        let path = std::env::temp_dir().join(format!("float-repair-{}.bin", std::process::id()));
        for cut in 0..=v.len() {
            std::fs::write(&path, &v[..cut]).unwrap();
            repair(&path).unwrap();
            let kept = std::fs::read(&path).unwrap();
            let whole = ends.iter().filter(|e| **e <= cut).count();
            match whole {
                0 => assert!(kept.is_empty(), "cut {cut}"),
                k => {
                    assert_eq!(kept.len(), ends[k - 1], "cut {cut}");
                    assert_eq!(parse(&kept).unwrap(), full[..k - 1], "cut {cut}");
                }
            }
        }
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn every_damaged_byte_is_found() {
        let mut v = Vec::new();
        let mut w = LogWriter::new(&mut v).unwrap();
        for t in 0..3 {
            let mut e = EncoderFrame::default();
            e.stamp.tick = t;
            w.write(&Record::Encoders(e)).unwrap();
        }
        assert_eq!(parse(&v).unwrap().len(), 3);
        for i in 0..v.len() {
            let mut d = v.clone();
            d[i] ^= 0x10;
            assert!(parse(&d).is_err(), "byte {i} flipped went unnoticed");
        }
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = parse(&bytes);
            let mut with_magic = MAGIC.to_vec();
            with_magic.extend_from_slice(&bytes);
            let _ = parse(&with_magic);
        }
    }
}
