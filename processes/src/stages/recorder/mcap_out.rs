//! `run.mcap`: one channel per service, every sample a JSON message with its JSON Schema,
//! so Foxglove Studio, Python's `mcap` reader or any MCAP tool decodes it without this
//! project's code.
//!
//! Each channel's topic is the iceoryx2 service name (`float/plant/truth`), its schema
//! the payload's versioned type name (`float::Truth::v2`) with the JSON Schema that
//! `schemars` derives from the wire type. A message's `publish_time` is the sample's
//! `stamp.sent_ns` (the publisher's monotonic clock), its `log_time` when the recorder
//! took it (the same clock), its `sequence` the count of samples on the channel. The
//! chunks are not compressed; [`McapOut::flush`] closes the open chunk, so a kill -9
//! loses at most what came since the last flush.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use schemars::JsonSchema;
use serde::Serialize;

/// An error of `run.mcap`.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    /// The file could not be created or written.
    #[error("{path}: {}", cause(error))]
    Write {
        /// The file.
        path: PathBuf,
        /// Why (the root cause shown, not chained: the message must fit a health).
        error: mcap::McapError,
    },
    /// A sample could not be encoded as JSON.
    #[error("{service}: cannot encode a sample: {source}")]
    Encode {
        /// The channel's service.
        service: String,
        /// Why.
        source: serde_json::Error,
    },
}

/// The root cause of an MCAP error: the OS's message for an I/O error ("File too large",
/// "No space left on device"), short enough for a health message.
fn cause(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io.to_string(),
        e => e.to_string(),
    }
}

/// A channel of `run.mcap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    id: u16,
}

/// The open `run.mcap` of a run.
pub struct McapOut {
    path: PathBuf,
    out: Option<Writer<BufWriter<File>>>,
    topics: Vec<String>,
    sequence: Vec<u32>,
    buf: Vec<u8>,
}

impl McapOut {
    /// Creates `file` in `dir` (an existing one is an error: a restarted recorder writes
    /// the next free `run.<n>.mcap`, see [`next_free`]).
    pub fn create(
        dir: &Path,
        file: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, McapError> {
        let path = dir.join(file);
        let err = |source| McapError::Write {
            path: path.clone(),
            error: source,
        };
        let f = File::options()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| err(e.into()))?;
        let opts = WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("float-rig recorder ", env!("CARGO_PKG_VERSION")));
        let mut out = opts.create(BufWriter::new(f)).map_err(err)?;
        out.write_metadata(&mcap::records::Metadata {
            name: "float-rig".into(),
            metadata,
        })
        .map_err(err)?;
        Ok(Self {
            path,
            out: Some(out),
            topics: Vec::new(),
            sequence: Vec::new(),
            buf: Vec::with_capacity(8192),
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Adds the channel of `service`, carrying `T` named `type_name`.
    pub fn channel<T: JsonSchema>(
        &mut self,
        service: &str,
        type_name: &str,
    ) -> Result<Channel, McapError> {
        let schema =
            serde_json::to_vec(&schemars::schema_for!(T)).map_err(|source| McapError::Encode {
                service: service.into(),
                source,
            })?;
        let out = self.writer()?;
        let sid = out
            .add_schema(type_name, "jsonschema", &schema)
            .map_err(|source| McapError::Write {
                path: self.path.clone(),
                error: source,
            })?;
        let out = self.writer()?;
        let id = out
            .add_channel(sid, service, "json", &BTreeMap::new())
            .map_err(|source| McapError::Write {
                path: self.path.clone(),
                error: source,
            })?;
        let i = usize::from(id);
        if self.topics.len() <= i {
            self.topics.resize(i + 1, String::new());
            self.sequence.resize(i + 1, 0);
        }
        self.topics[i] = service.into();
        Ok(Channel { id })
    }

    /// Writes `sample` on `ch`, published at `publish_ns`, taken at `log_ns`; returns the
    /// bytes of its JSON.
    pub fn write<T: Serialize>(
        &mut self,
        ch: Channel,
        sample: &T,
        publish_ns: u64,
        log_ns: u64,
    ) -> Result<usize, McapError> {
        let i = usize::from(ch.id);
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, sample).map_err(|source| McapError::Encode {
            service: self.topics[i].clone(),
            source,
        })?;
        let sequence = self.sequence[i];
        self.sequence[i] = sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: ch.id,
            sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        let n = self.buf.len();
        let path = self.path.clone();
        let Some(out) = self.out.as_mut() else {
            return Ok(0);
        };
        out.write_to_known_channel(&header, &self.buf)
            .map_err(|source| McapError::Write {
                path,
                error: source,
            })?;
        Ok(n)
    }

    /// Closes the open chunk and writes it out: everything so far survives a kill -9.
    pub fn flush(&mut self) -> Result<(), McapError> {
        let path = self.path.clone();
        match self.out.as_mut() {
            Some(o) => o.flush().map_err(|source| McapError::Write {
                path,
                error: source,
            }),
            None => Ok(()),
        }
    }

    /// Writes the summary and the footer: the file is complete.
    pub fn finish(&mut self) -> Result<(), McapError> {
        let path = self.path.clone();
        if let Some(mut o) = self.out.take() {
            o.finish().map_err(|source| McapError::Write {
                path,
                error: source,
            })?;
        }
        Ok(())
    }

    fn writer(&mut self) -> Result<&mut Writer<BufWriter<File>>, McapError> {
        let path = self.path.clone();
        self.out.as_mut().ok_or(McapError::Write {
            path,
            error: mcap::McapError::Io(std::io::Error::other("the file is finished")),
        })
    }
}

/// `run.mcap`, or for a restarted recorder the first of `run.1.mcap`, `run.2.mcap`, ...
/// that does not exist in `dir`.
pub fn next_free(dir: &Path) -> String {
    if !dir.join("run.mcap").exists() {
        return "run.mcap".into();
    }
    (1..)
        .map(|n| format!("run.{n}.mcap"))
        .find(|f| !dir.join(f).exists())
        .expect("a free name")
}
