//! Per-tick timing records: what each process did when, for `float bench`.
//!
//! Published by every process when the rig's `[timing] record` is set (one 88-byte
//! [`TickRecord`] per cycle on `float/<process>/timing`); the recorder writes them to
//! `timing_<process>.bin`.

use std::io::Write;
use std::path::Path;

use crate::rig::config::TimingConfig;

pub use crate::wire::TickRecord;

const TICK_MAGIC: &[u8; 8] = b"FLTTICK2";
/// The magic of the first version's files (48-byte records: no CPU times, no parts).
const TICK_MAGIC_V1: &[u8; 8] = b"FLTTICK1";
/// The bytes of a record: the eleven `u64` of [`TickRecord`].
pub const TICK_RECORD_BYTES: usize = 88;

/// The per-tick timing records of one process, `timing_<process>.bin` in the run folder
/// (the recorder's): the 8-byte magic `FLTTICK2`, then 88 bytes per record (the fields of
/// [`TickRecord`] in order, `u64` little-endian). Buffered;
/// [`TickLog::flush`] writes them out. A restarted recorder appends to the file. Without
/// `[timing] record` or a run folder every call is a no-op.
pub struct TickLog {
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl TickLog {
    /// The log of `process`, or a no-op log without `[timing] record` or a run folder.
    pub fn create(
        timing: &TimingConfig,
        run_dir: Option<&Path>,
        process: &str,
    ) -> std::io::Result<Self> {
        let Some(dir) = run_dir.filter(|_| timing.record) else {
            return Ok(Self { out: None });
        };
        let path = dir.join(format!("timing_{process}.bin"));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        // A record torn by a kill of the writer is cut before appending.
        let len = f.metadata()?.len();
        let n = TICK_RECORD_BYTES as u64;
        if len > 8 && (len - 8) % n != 0 {
            f.set_len(len - (len - 8) % n)?;
        }
        let empty = len == 0;
        let mut out = std::io::BufWriter::with_capacity(64 * 1024, f);
        if empty {
            out.write_all(TICK_MAGIC)?;
        }
        Ok(Self { out: Some(out) })
    }

    /// Whether records are written.
    pub fn enabled(&self) -> bool {
        self.out.is_some()
    }

    /// Appends one record.
    #[inline]
    pub fn push(&mut self, r: &TickRecord) -> std::io::Result<()> {
        let Some(out) = self.out.as_mut() else {
            return Ok(());
        };
        let mut b = [0u8; TICK_RECORD_BYTES];
        for (i, v) in fields(r).iter().enumerate() {
            b[8 * i..8 * i + 8].copy_from_slice(&v.to_le_bytes());
        }
        out.write_all(&b)
    }

    /// Writes the buffered records out.
    pub fn flush(&mut self) -> std::io::Result<()> {
        match self.out.as_mut() {
            Some(o) => o.flush(),
            None => Ok(()),
        }
    }
}

/// The fields of a record in file order.
fn fields(r: &TickRecord) -> [u64; TICK_RECORD_BYTES / 8] {
    [
        r.tick,
        r.due_ns,
        r.start_ns,
        r.recv_ns,
        r.sent_ns,
        r.compute_ns,
        r.cpu_ns,
        r.runq_ns,
        r.parts_ns[0],
        r.parts_ns[1],
        r.parts_ns[2],
    ]
}

/// Reads a file written by [`TickLog`] (a torn last record is dropped); a file of the
/// first version (`FLTTICK1`, 48-byte records) reads with the later fields 0.
pub fn read_tick_log(path: &Path) -> std::io::Result<Vec<TickRecord>> {
    let b = std::fs::read(path)?;
    let size = match b.get(..8) {
        Some(m) if m == TICK_MAGIC => TICK_RECORD_BYTES,
        Some(m) if m == TICK_MAGIC_V1 => 48,
        _ => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: not a tick log", path.display()),
            ))
        }
    };
    let u = |c: &[u8], i: usize| {
        c.get(8 * i..8 * i + 8)
            .map_or(0, |x| u64::from_le_bytes(x.try_into().unwrap()))
    };
    Ok(b[8..]
        .chunks_exact(size)
        .map(|c| TickRecord {
            tick: u(c, 0),
            due_ns: u(c, 1),
            start_ns: u(c, 2),
            recv_ns: u(c, 3),
            sent_ns: u(c, 4),
            compute_ns: u(c, 5),
            cpu_ns: u(c, 6),
            runq_ns: u(c, 7),
            parts_ns: [u(c, 8), u(c, 9), u(c, 10)],
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_logs_round_trip_and_are_off_by_default() {
        let dir = std::env::temp_dir().join(format!("float-ticklog-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut timing = TimingConfig::default();
        let mut off = TickLog::create(&timing, Some(&dir), "psd").unwrap();
        assert!(!off.enabled());
        off.push(&TickRecord::default()).unwrap();
        assert!(!dir.join("timing_psd.bin").exists());
        timing.record = true;
        let r = |k: u64| TickRecord {
            tick: k,
            due_ns: 1,
            start_ns: 2,
            recv_ns: 3,
            sent_ns: 4 + k,
            compute_ns: 5,
            cpu_ns: 6,
            runq_ns: 7,
            parts_ns: [8, 9, 10 + k],
        };
        for k in 0..2 {
            // A restart appends.
            let mut log = TickLog::create(&timing, Some(&dir), "psd").unwrap();
            log.push(&r(k)).unwrap();
            log.flush().unwrap();
        }
        let back = read_tick_log(&dir.join("timing_psd.bin")).unwrap();
        assert_eq!(back, vec![r(0), r(1)]);
        // A first-version file: six fields per record, the rest read as 0.
        let mut v1 = b"FLTTICK1".to_vec();
        for x in [7u64, 1, 2, 3, 4, 5] {
            v1.extend(x.to_le_bytes());
        }
        std::fs::write(dir.join("v1.bin"), v1).unwrap();
        let old = read_tick_log(&dir.join("v1.bin")).unwrap();
        assert_eq!(
            old,
            vec![TickRecord {
                tick: 7,
                due_ns: 1,
                start_ns: 2,
                recv_ns: 3,
                sent_ns: 4,
                compute_ns: 5,
                ..TickRecord::default()
            }]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
