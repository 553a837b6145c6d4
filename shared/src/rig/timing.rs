//! Per-tick timing records: what each process did when, for `float bench`.
//!
//! Published by every process when the rig's `[timing] record` is set (one 48-byte
//! [`TickRecord`] per cycle on `float/<process>/timing`); the recorder writes them to
//! `timing_<process>.bin`.

use std::io::Write;
use std::path::Path;

use crate::rig::config::TimingConfig;

pub use crate::wire::TickRecord;

const TICK_MAGIC: &[u8; 8] = b"FLTTICK1";

/// The per-tick timing records of one process, `timing_<process>.bin` in the run folder
/// (the recorder's): the 8-byte magic, then 48 bytes per record, little-endian. Buffered;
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
        if len > 8 && (len - 8) % 48 != 0 {
            f.set_len(len - (len - 8) % 48)?;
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
        let mut b = [0u8; 48];
        for (i, v) in [
            r.tick,
            r.due_ns,
            r.start_ns,
            r.recv_ns,
            r.sent_ns,
            r.compute_ns,
        ]
        .iter()
        .enumerate()
        {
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

/// Reads a file written by [`TickLog`] (a torn last record is dropped).
pub fn read_tick_log(path: &Path) -> std::io::Result<Vec<TickRecord>> {
    let b = std::fs::read(path)?;
    if b.len() < 8 || &b[..8] != TICK_MAGIC {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: not a tick log", path.display()),
        ));
    }
    let u = |c: &[u8], i: usize| u64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap());
    Ok(b[8..]
        .chunks_exact(48)
        .map(|c| TickRecord {
            tick: u(c, 0),
            due_ns: u(c, 1),
            start_ns: u(c, 2),
            recv_ns: u(c, 3),
            sent_ns: u(c, 4),
            compute_ns: u(c, 5),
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
        };
        for k in 0..2 {
            // A restart appends.
            let mut log = TickLog::create(&timing, Some(&dir), "psd").unwrap();
            log.push(&r(k)).unwrap();
            log.flush().unwrap();
        }
        let back = read_tick_log(&dir.join("timing_psd.bin")).unwrap();
        assert_eq!(back, vec![r(0), r(1)]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
