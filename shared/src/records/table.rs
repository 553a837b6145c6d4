//! Tables: CSV files of typed rows, written and read with the `csv` crate and serde.
//!
//! A [`Table`] names a file and its header; its rows are a `#[derive(Serialize,
//! Deserialize)]` type whose fields are the columns, in order. Writing quotes what needs
//! quoting (a name with a comma or a quote cannot break a row); reading checks the
//! header, the number of fields and every value, and names the file and the line of the
//! first problem. Numbers are written in the shortest form that reads back to the same
//! `f64` (the csv crate's `ryu`), so a record read back is bit-identical to what was
//! written.

use std::fs::File;
use std::io::Write;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

/// A CSV file of rows `R`: its name in a record folder and its header.
#[derive(Debug)]
pub struct Table<R> {
    /// File name.
    pub file: &'static str,
    /// Column names, in the order of `R`'s fields.
    pub header: &'static [&'static str],
    rows: PhantomData<fn() -> R>,
}

impl<R> Clone for Table<R> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<R> Copy for Table<R> {}

/// A problem reading or writing a table.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The file has no header line.
    #[error("{path}: empty file, expected the header `{expected}`")]
    Empty {
        /// The file.
        path: PathBuf,
        /// The header expected.
        expected: String,
    },
    /// The header is not the table's.
    #[error("{path}: line {line}: the header is `{found}`, expected `{expected}`")]
    Header {
        /// The file.
        path: PathBuf,
        /// Its line.
        line: u64,
        /// The header found.
        found: String,
        /// The header expected.
        expected: String,
    },
    /// A row does not parse (wrong number of fields, a value of the wrong type, a torn
    /// last line).
    #[error("{path}: line {line}: {msg}")]
    Row {
        /// The file.
        path: PathBuf,
        /// Its line.
        line: u64,
        /// What is wrong.
        msg: String,
    },
}

impl TableError {
    fn io(path: &Path, source: impl Into<std::io::Error>) -> Self {
        TableError::Io {
            path: path.to_path_buf(),
            source: source.into(),
        }
    }
}

fn csv_io(path: &Path, e: csv::Error) -> TableError {
    match e.into_kind() {
        csv::ErrorKind::Io(io) => TableError::io(path, io),
        other => TableError::Row {
            path: path.to_path_buf(),
            line: 0,
            msg: format!("{other:?}"),
        },
    }
}

impl<R: Serialize + DeserializeOwned> Table<R> {
    /// The table `file` with columns `header`.
    pub const fn new(file: &'static str, header: &'static [&'static str]) -> Self {
        Self {
            file,
            header,
            rows: PhantomData,
        }
    }

    /// The header as one line of text (`t,body,mass,...`).
    pub fn header_line(&self) -> String {
        self.header.join(",")
    }

    /// The table's file in `dir`.
    pub fn path(&self, dir: &Path) -> PathBuf {
        dir.join(self.file)
    }

    /// Creates the table in `dir` (replacing a file of its name) and writes its header.
    pub fn create(&self, dir: &Path) -> Result<TableWriter<R>, TableError> {
        let path = self.path(dir);
        let f = File::create(&path).map_err(|e| TableError::io(&path, e))?;
        TableWriter::new(f, path, self.header, true)
    }

    /// Opens the table in `dir` to append rows (a restarted process goes on with the
    /// record of its run); a new or empty file gets the header first.
    pub fn append(&self, dir: &Path) -> Result<TableWriter<R>, TableError> {
        let path = self.path(dir);
        let f = std::fs::OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(&path)
            .map_err(|e| TableError::io(&path, e))?;
        cut_torn_line(&f).map_err(|e| TableError::io(&path, e))?;
        let empty = f.metadata().map_err(|e| TableError::io(&path, e))?.len() == 0;
        TableWriter::new(f, path, self.header, empty)
    }

    /// The last data row of the file in `dir` (a torn last line ignored); `None` if there
    /// is none. Reads only the file's tail.
    pub fn last_row(&self, dir: &Path) -> Result<Option<R>, TableError>
    where
        R: DeserializeOwned,
    {
        use std::io::{Read, Seek, SeekFrom};
        let path = self.path(dir);
        let mut f = File::open(&path).map_err(|e| TableError::io(&path, e))?;
        let len = f.metadata().map_err(|e| TableError::io(&path, e))?.len();
        let from = len.saturating_sub(64 * 1024);
        f.seek(SeekFrom::Start(from))
            .map_err(|e| TableError::io(&path, e))?;
        let mut tail = Vec::new();
        f.read_to_end(&mut tail)
            .map_err(|e| TableError::io(&path, e))?;
        let Some(end) = tail.iter().rposition(|b| *b == b'\n') else {
            return Ok(None);
        };
        let start = tail[..end]
            .iter()
            .rposition(|b| *b == b'\n')
            .map_or(0, |i| i + 1);
        if from == 0 && start == 0 {
            return Ok(None); // only the header
        }
        let line = &tail[start..=end];
        let mut rd = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(line);
        let mut rec = csv::StringRecord::new();
        match rd.read_record(&mut rec) {
            Ok(true) => {
                let hdr = csv::StringRecord::from(self.header.to_vec());
                rec.deserialize(Some(&hdr))
                    .map(Some)
                    .map_err(|e| csv_io(&path, e))
            }
            Ok(false) => Ok(None),
            Err(e) => Err(csv_io(&path, e)),
        }
    }

    /// A writer of rows into any byte sink (the header written first).
    pub fn writer<W: Write>(&self, w: W) -> Result<TableWriter<R, W>, TableError> {
        TableWriter::new(w, PathBuf::from(self.file), self.header, true)
    }

    /// Calls `f` on every row of the table in `dir`, in order, with its line number;
    /// stops at the first error (of the file or of `f`).
    pub fn for_each(
        &self,
        dir: &Path,
        mut f: impl FnMut(R, u64) -> Result<(), TableError>,
    ) -> Result<(), TableError> {
        let path = self.path(dir);
        let file = File::open(&path).map_err(|e| TableError::io(&path, e))?;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .from_reader(std::io::BufReader::new(file));
        let mut record = csv::StringRecord::new();
        let mut seen_header = false;
        loop {
            match reader.read_record(&mut record) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line());
                    return Err(match csv_io(&path, e) {
                        TableError::Row { msg, .. } => TableError::Row { path, line, msg },
                        other => other,
                    });
                }
            }
            let line = record.position().map_or(0, |p| p.line());
            if !seen_header {
                let found: Vec<&str> = record
                    .iter()
                    .enumerate()
                    .map(|(i, s)| {
                        if i == 0 {
                            s.trim_start_matches('\u{feff}')
                        } else {
                            s
                        }
                    })
                    .collect();
                if found != self.header {
                    return Err(TableError::Header {
                        path,
                        line,
                        found: found.join(","),
                        expected: self.header_line(),
                    });
                }
                seen_header = true;
                continue;
            }
            if record.len() != self.header.len() {
                return Err(TableError::Row {
                    path,
                    line,
                    msg: format!(
                        "{} fields, expected {} (`{}`)",
                        record.len(),
                        self.header.len(),
                        self.header_line()
                    ),
                });
            }
            let row: R = record.deserialize(None).map_err(|e| {
                let col = match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => err
                        .field()
                        .and_then(|i| self.header.get(i as usize))
                        .map(|c| format!("column `{c}`: "))
                        .unwrap_or_default(),
                    _ => String::new(),
                };
                let msg = match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => err.kind().to_string(),
                    k => format!("{k:?}"),
                };
                TableError::Row {
                    path: path.clone(),
                    line,
                    msg: format!("{col}{msg}"),
                }
            })?;
            f(row, line)?;
        }
        if !seen_header {
            return Err(TableError::Empty {
                path,
                expected: self.header_line(),
            });
        }
        Ok(())
    }

    /// Every row of the table in `dir`.
    pub fn read(&self, dir: &Path) -> Result<Vec<R>, TableError> {
        let mut v = Vec::new();
        self.for_each(dir, |r, _| {
            v.push(r);
            Ok(())
        })?;
        Ok(v)
    }
}

/// Truncates `f` after its last newline: a row torn by a kill of its writer is dropped
/// before more rows are appended (else the next row would continue the torn one).
fn cut_torn_line(f: &File) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    let len = f.metadata()?.len();
    if len == 0 {
        return Ok(());
    }
    let mut r = f;
    let from = len.saturating_sub(64 * 1024);
    r.seek(SeekFrom::Start(from))?;
    let mut tail = Vec::new();
    r.read_to_end(&mut tail)?;
    let keep = match tail.iter().rposition(|b| *b == b'\n') {
        Some(i) => from + i as u64 + 1,
        None if from == 0 => 0,
        // A last line of more than 64 KiB: no row of ours is that long; leave it.
        None => len,
    };
    if keep < len {
        f.set_len(keep)?;
    }
    Ok(())
}

/// Writes the rows of one table.
pub struct TableWriter<R, W: Write = File> {
    inner: csv::Writer<W>,
    path: PathBuf,
    rows: PhantomData<fn(R)>,
}

impl<R: Serialize, W: Write> TableWriter<R, W> {
    fn new(
        w: W,
        path: PathBuf,
        header: &[&str],
        write_header: bool,
    ) -> Result<TableWriter<R, W>, TableError>
    where
        W: Write,
    {
        let mut inner = csv::WriterBuilder::new()
            .has_headers(false)
            .buffer_capacity(1 << 16)
            .from_writer(w);
        if write_header {
            inner.write_record(header).map_err(|e| csv_io(&path, e))?;
        }
        Ok(TableWriter {
            inner,
            path,
            rows: PhantomData,
        })
    }

    /// Writes one row.
    pub fn write(&mut self, row: &R) -> Result<(), TableError> {
        self.inner.serialize(row).map_err(|e| csv_io(&self.path, e))
    }

    /// Writes the buffered rows out.
    pub fn flush(&mut self) -> Result<(), TableError> {
        self.inner
            .flush()
            .map_err(|e| TableError::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use crate::records::{ActuationRow, ACTUATION};

    fn row(tick: u64) -> ActuationRow {
        ActuationRow {
            tick,
            t: tick as f64 * 0.01,
            cmd_tick: tick,
            fresh: 1,
            safe: 0,
            valves_open_s: 0.5,
            joints_held: 0,
        }
    }

    /// A writer killed mid-row leaves a torn last line: appending cuts it, so the next
    /// row starts a line of its own, and `last_row` sees the last whole row.
    #[test]
    fn append_cuts_a_torn_last_row_and_last_row_reads_the_tail() {
        let dir = std::env::temp_dir().join(format!("float-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = ACTUATION.create(&dir).unwrap();
        w.flush().unwrap();
        assert_eq!(ACTUATION.last_row(&dir).unwrap(), None, "only the header");
        for k in 0..3 {
            w.write(&row(k)).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let path = ACTUATION.path(&dir);
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("3,0.03,3,1"); // torn
        std::fs::write(&path, &text).unwrap();
        assert_eq!(ACTUATION.last_row(&dir).unwrap(), Some(row(2)));
        let mut w = ACTUATION.append(&dir).unwrap();
        w.write(&row(3)).unwrap();
        w.flush().unwrap();
        let mut got = Vec::new();
        ACTUATION
            .for_each(&dir, |r, _| {
                got.push(r.tick);
                Ok(())
            })
            .unwrap();
        assert_eq!(got, [0, 1, 2, 3]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
