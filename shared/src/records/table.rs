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
            .append(true)
            .open(&path)
            .map_err(|e| TableError::io(&path, e))?;
        let empty = f.metadata().map_err(|e| TableError::io(&path, e))?.len() == 0;
        TableWriter::new(f, path, self.header, empty)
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
