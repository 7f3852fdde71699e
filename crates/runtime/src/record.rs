//! MCAP recording of every topic (JSON messages with a jsonschema per channel, which
//! Foxglove opens directly).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::error::{Result, RuntimeError};
use crate::topic::{Mailbox, Topic, key_expr};

/// Writes messages of the bus to an MCAP file: one channel per topic, named by its key
/// expression (`walkvision/<robot>/<topic>`), `json` message encoding, `jsonschema` schema.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: Vec<Option<u16>>,
    sequence: Vec<u32>,
    buf: Vec<u8>,
    path: PathBuf,
    robot: String,
    messages: u64,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish()
    }
}

fn log_err(path: &Path, e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Log {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

impl Recorder {
    /// Creates `path` (parent directories included).
    pub fn create(path: &Path, robot: &str) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RuntimeError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let file = File::create(path).map_err(|source| RuntimeError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library("walkvision-runtime");
        let writer = opts
            .create(BufWriter::new(file))
            .map_err(|e| log_err(path, e))?;
        Ok(Self {
            writer,
            channels: vec![None; Topic::ALL.len()],
            sequence: vec![0; Topic::ALL.len()],
            buf: Vec::with_capacity(4096),
            path: path.to_owned(),
            robot: robot.to_owned(),
            messages: 0,
        })
    }

    fn channel(&mut self, topic: Topic) -> Result<u16> {
        let i = topic.index();
        if let Some(id) = self.channels[i] {
            return Ok(id);
        }
        let schema = self
            .writer
            .add_schema(topic.schema(), "jsonschema", topic.json_schema().as_bytes())
            .map_err(|e| log_err(&self.path, e))?;
        let id = self
            .writer
            .add_channel(
                schema,
                &key_expr(&self.robot, topic),
                "json",
                &BTreeMap::new(),
            )
            .map_err(|e| log_err(&self.path, e))?;
        self.channels[i] = Some(id);
        Ok(id)
    }

    /// Records `topic`'s message of `mailbox` at `log_time_ns` (the header's stamp is the
    /// publish time).
    pub fn record(&mut self, topic: Topic, mailbox: &Mailbox, log_time_ns: u64) -> Result<()> {
        let channel_id = self.channel(topic)?;
        mailbox.encode(topic, &mut self.buf);
        let i = topic.index();
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence[i],
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        self.messages += 1;
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| log_err(&self.path, e))
    }

    /// Messages recorded so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.writer.finish().map_err(|e| log_err(&self.path, e))?;
        Ok(self.path)
    }
}

/// Reads an MCAP file written by [`Recorder`]: `(channel topic, log_time_ns, JSON payload)`
/// per message, in file order.
pub fn read_mcap(path: &Path) -> Result<Vec<(String, u64, Vec<u8>)>> {
    let bytes = std::fs::read(path).map_err(|source| RuntimeError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| log_err(path, e))? {
        let m = m.map_err(|e| log_err(path, e))?;
        out.push((m.channel.topic.clone(), m.log_time, m.data.into_owned()));
    }
    Ok(out)
}
