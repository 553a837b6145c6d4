//! Reading a run's `run.mcap` as a stream: the scenario it carries, then its messages one
//! by one, each with its topic (the service name) and its JSON payload. What `float
//! export` writes the CSV folder from, and what `float view` draws a run from.
//!
//! Bounded memory whatever the file's size (one record at a time). A file torn by a
//! kill -9 (its last chunk cut short, no summary) gives every complete record before the
//! damage, then [`Item::Damage`] with where it starts; a file that is not MCAP, or one
//! without the recorder's scenario before its first message, is refused.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use float_shared::scenario::Scenario;
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use crate::stages::recorder::SCENARIO_KEY;

/// Why a run's MCAP file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Not an MCAP file (bad input).
    #[error("{0}: not an MCAP file (no MCAP magic at its start)")]
    NotMcap(PathBuf),
    /// An MCAP file without the recorder's scenario (bad input).
    #[error(
        "{0}: no `{SCENARIO_KEY}` metadata before the first message: not a run.mcap of float up"
    )]
    NoScenario(PathBuf),
    /// The scenario it carries does not load (bad input).
    #[error("{file}: its scenario: {msg}")]
    Scenario {
        /// The MCAP file.
        file: PathBuf,
        /// Why.
        msg: String,
    },
    /// Reading the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl ReadError {
    /// Whether it is bad input (exit 2) rather than a failure (exit 1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, ReadError::Io { .. })
    }
}

/// One item of a run's MCAP file, in file order.
#[derive(Debug)]
pub enum Item {
    /// The scenario the run was recorded with: the first item, unless the file is
    /// damaged before it ([`Item::Damage`]).
    Scenario(Box<Scenario>),
    /// One recorded sample.
    Message {
        /// Its topic: the service's name (`float/plant/truth`, ...).
        topic: String,
        /// When the recorder took it (host monotonic clock, ns).
        log_time: u64,
        /// The payload: the wire type as JSON.
        data: Vec<u8>,
    },
    /// The file is damaged here (the reason, and the byte offset it was found at):
    /// every item before it was complete; nothing follows.
    Damage(String, u64),
}

/// A run's MCAP file, read as a stream of [`Item`]s.
pub struct RunReader {
    path: PathBuf,
    file: File,
    reader: LinearReader,
    topics: BTreeMap<u16, String>,
    offset: u64,
    scenario: bool,
    done: bool,
}

impl RunReader {
    /// Opens `path`, refusing a file that does not start with MCAP's magic.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let mut magic = [0u8; 8];
        let n = read_full(&mut file, &mut magic).map_err(io)?;
        if n < magic.len() || magic != mcap::MAGIC {
            return Err(ReadError::NotMcap(path.to_path_buf()));
        }
        Ok(Self {
            path: path.to_path_buf(),
            file: File::open(path).map_err(io)?,
            reader: LinearReader::new(),
            topics: BTreeMap::new(),
            offset: 0,
            scenario: false,
            done: false,
        })
    }

    /// The next item; `None` at the end of the file (or after [`Item::Damage`]). A
    /// message before the scenario, or a file that ends without one, is
    /// [`ReadError::NoScenario`].
    pub fn next_item(&mut self) -> Result<Option<Item>, ReadError> {
        while !self.done {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    break;
                }
                Some(Ok(e)) => e,
                Some(Err(e)) => return Ok(Some(self.damage(e.to_string()))),
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need);
                    let n = read_full(&mut self.file, buf).map_err(|source| ReadError::Io {
                        path: self.path.clone(),
                        source,
                    })?;
                    self.reader.notify_read(n);
                    self.offset += n as u64;
                }
                LinearReadEvent::Record { data, opcode } => {
                    let rec = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            let why = e.to_string();
                            return Ok(Some(self.damage(why)));
                        }
                    };
                    match rec {
                        Record::Metadata(m) if !self.scenario => {
                            if let Some(text) = m.metadata.get(SCENARIO_KEY) {
                                let where_ = format!("{}: {SCENARIO_KEY}", self.path.display());
                                let sc = Scenario::from_str(text, &where_, "run").map_err(|e| {
                                    ReadError::Scenario {
                                        file: self.path.clone(),
                                        msg: e.to_string(),
                                    }
                                })?;
                                self.scenario = true;
                                return Ok(Some(Item::Scenario(Box::new(sc))));
                            }
                        }
                        Record::Channel(c) => {
                            self.topics.insert(c.id, c.topic);
                        }
                        Record::Message { header, data } => {
                            let Some(topic) = self.topics.get(&header.channel_id) else {
                                continue;
                            };
                            if !self.scenario {
                                return Err(ReadError::NoScenario(self.path.clone()));
                            }
                            return Ok(Some(Item::Message {
                                topic: topic.clone(),
                                log_time: header.log_time,
                                data: data.into_owned(),
                            }));
                        }
                        _ => {}
                    }
                }
            }
        }
        if !self.scenario {
            return Err(ReadError::NoScenario(self.path.clone()));
        }
        Ok(None)
    }

    /// Where the file has been read up to (bytes).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    fn damage(&mut self, why: String) -> Item {
        self.done = true;
        Item::Damage(why, self.offset)
    }
}

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_full(f: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}
