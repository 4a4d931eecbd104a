//! Recording to MCAP and serving the Foxglove WebSocket protocol: a generic sink that an
//! application's drain task (its recorder) registers channels with and writes encoded
//! messages to, off the real-time path. Nothing here knows the application's messages:
//! they arrive as bytes with their schema (Foxglove's protobuf schemas, or the
//! application's own).
//!
//! - [`McapSink`]: one MCAP file, zstd chunks, one channel per registered topic; each
//!   message is stamped with log time = the block's publish time (Unix ns) and publish
//!   time = the block's logical time (ns from the run's start); metadata records and
//!   attachments.
//! - [`LiveSink`]: the same channels served over the Foxglove WebSocket protocol
//!   (`foxglove::WebSocketServer`, its own Tokio threads), decimated by the caller.
//! - [`Sinks`]: both behind one channel registration, each with its own decimation.
//! - [`timing`]: every task's cycles from the launch's timing logs as channels.
//! - [`copy_file`]: a finished file's channels and messages into a new sink (how the
//!   launcher adds the report and the timing to the recorder's file after the run).

pub mod timing;

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use foxglove::Schema;

/// An MCAP file or live view that cannot be written, read or served.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    /// The file could not be created, written or read.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The live view could not be started.
    #[error("live view on {addr}: {message}")]
    Live {
        /// The address asked for.
        addr: String,
        /// What failed.
        message: String,
    },
}

type Result<T> = core::result::Result<T, McapError>;

/// The name of the recording in a run folder.
pub const FILE_NAME: &str = "record.mcap";

/// The zstd chunk size (bytes, uncompressed): the default of the `mcap` crate (768 KiB)
/// keeps a reader's seeks cheap.
const CHUNK_BYTES: u64 = 768 * 1024;

/// zstd level 1 (its fastest standard level): level 3, the library's default, cost the
/// paper's `sim` twice the compression time for files 6 % smaller (docs/BENCHMARKS.md,
/// "Recording to MCAP").
const ZSTD_LEVEL: u32 = 1;

/// A channel registered with a sink, by index in registration order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chan(pub usize);

/// One MCAP file being written.
pub struct McapSink {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    /// MCAP channel ids and next sequence numbers, by [`Chan`].
    ids: Vec<(u16, u32)>,
    /// Schema ids by name (a schema is written once for every channel using it).
    schemas: BTreeMap<String, u16>,
    /// Messages written.
    pub messages: u64,
}

impl McapSink {
    /// Creates `path` (zstd chunks, profile empty: not a ROS bag).
    pub fn create(path: &Path) -> Result<Self> {
        let f = File::create(path).map_err(|e| file_err(path, e))?;
        let w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            // In the writing thread: no pool of compression threads beside the tasks
            // (the crate's default is one per physical CPU).
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .library(concat!("flotilla-runtime ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, f))
            .map_err(|e| file_err(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            w,
            ids: Vec::new(),
            schemas: BTreeMap::new(),
            messages: 0,
        })
    }

    /// Registers a channel on `topic` with `schema` (message encoding from the schema:
    /// `protobuf` for a protobuf schema, else the schema's encoding).
    pub fn channel(&mut self, topic: &str, schema: &Schema) -> Result<Chan> {
        let sid = match self.schemas.get(&schema.name) {
            Some(&id) => id,
            None => {
                let id = self
                    .w
                    .add_schema(&schema.name, &schema.encoding, &schema.data)
                    .map_err(|e| file_err(&self.path, e))?;
                self.schemas.insert(schema.name.clone(), id);
                id
            }
        };
        let id = self
            .w
            .add_channel(sid, topic, message_encoding(schema), &BTreeMap::new())
            .map_err(|e| file_err(&self.path, e))?;
        self.ids.push((id, 0));
        Ok(Chan(self.ids.len() - 1))
    }

    /// Writes one message on `ch`: `log_ns` Unix ns, `publish_ns` logical ns.
    pub fn write(&mut self, ch: Chan, log_ns: u64, publish_ns: u64, data: &[u8]) -> Result<()> {
        let (id, seq) = &mut self.ids[ch.0];
        *seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id: *id,
            sequence: *seq,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.messages += 1;
        self.w
            .write_to_known_channel(&h, data)
            .map_err(|e| file_err(&self.path, e))
    }

    /// Writes a metadata record `name` (e.g. the run's report).
    pub fn metadata(&mut self, name: &str, map: BTreeMap<String, String>) -> Result<()> {
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata: map,
            })
            .map_err(|e| file_err(&self.path, e))
    }

    /// Attaches a file (e.g. the configuration) at `log_ns`.
    pub fn attach(&mut self, name: &str, media_type: &str, log_ns: u64, data: &[u8]) -> Result<()> {
        self.w
            .attach(&mcap::Attachment {
                log_time: log_ns,
                create_time: log_ns,
                name: name.into(),
                media_type: media_type.into(),
                data: Cow::Borrowed(data),
            })
            .map_err(|e| file_err(&self.path, e))
    }

    /// Writes the summary and footer and closes the file; returns its size in bytes.
    pub fn finish(mut self) -> Result<u64> {
        self.w.finish().map_err(|e| file_err(&self.path, e))?;
        drop(self.w);
        std::fs::metadata(&self.path)
            .map(|m| m.len())
            .map_err(|e| file_err(&self.path, e))
    }
}

fn message_encoding(s: &Schema) -> &str {
    match s.encoding.as_str() {
        "protobuf" => "protobuf",
        "jsonschema" => "json",
        e => e,
    }
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> McapError {
    McapError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The Foxglove WebSocket server of a live view, with its own context: only what is
/// logged to it is served (never the process's default context).
pub struct LiveSink {
    ctx: Arc<foxglove::Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    chans: Vec<Arc<foxglove::RawChannel>>,
    /// The port it listens on.
    pub port: u16,
}

impl LiveSink {
    /// Serves on `addr` (`host:port`; port 0: any free port).
    pub fn start(addr: &str, name: &str) -> Result<Self> {
        let err = |m: String| McapError::Live {
            addr: addr.into(),
            message: m,
        };
        let (host, port) = addr
            .rsplit_once(':')
            .ok_or_else(|| err("expected host:port, e.g. 127.0.0.1:8765".into()))?;
        let port: u16 = port
            .parse()
            .map_err(|_| err(format!("port {port:?} is not a number 0..=65535")))?;
        let ctx = foxglove::Context::new();
        let server = ctx
            .websocket_server()
            .name(name)
            .bind(host, port)
            .start_blocking()
            .map_err(|e| err(e.to_string()))?;
        let port = server.port();
        Ok(Self {
            ctx,
            server: Some(server),
            chans: Vec::new(),
            port,
        })
    }

    /// Registers a channel (in the same order as the MCAP sink's, so one [`Chan`] names
    /// both).
    pub fn channel(&mut self, topic: &str, schema: &Schema) -> Result<Chan> {
        let c = self
            .ctx
            .channel_builder(topic)
            .schema(Some(schema.clone()))
            .message_encoding(message_encoding(schema))
            .build_raw()
            .map_err(|e| McapError::Live {
                addr: format!("port {}", self.port),
                message: e.to_string(),
            })?;
        self.chans.push(c);
        Ok(Chan(self.chans.len() - 1))
    }

    /// Sends one message to the subscribed clients (nothing when none is subscribed).
    pub fn write(&self, ch: Chan, log_ns: u64, data: &[u8]) {
        let c = &self.chans[ch.0];
        if c.has_sinks() {
            c.log_with_meta(data, foxglove::PartialMetadata::with_log_time(log_ns));
        }
    }

    /// Whether `ch` has a subscriber (so the caller can skip encoding).
    pub fn wanted(&self, ch: Chan) -> bool {
        self.chans[ch.0].has_sinks()
    }
}

impl Drop for LiveSink {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            s.stop().wait_blocking();
        }
    }
}

/// The MCAP file and the live view behind one channel registration, each with its own
/// decimation: a message of logical step `k` goes to the file when `k` is a multiple of
/// `file_every`, to the live view when it is a multiple of `live_every`.
#[derive(Default)]
pub struct Sinks {
    /// The file.
    pub file: Option<McapSink>,
    /// The live view.
    pub live: Option<LiveSink>,
    /// File decimation (steps, >= 1).
    pub file_every: u64,
    /// Live decimation (steps, >= 1).
    pub live_every: u64,
    /// Messages that could not be written (the first error is kept).
    pub errors: u64,
    /// The first error.
    pub error: Option<String>,
}

impl Sinks {
    /// Whether step `k` goes anywhere (encode only then).
    #[inline]
    pub fn wants(&self, k: u64) -> bool {
        (self.file.is_some() && k.is_multiple_of(self.file_every.max(1)))
            || (self.live.is_some() && k.is_multiple_of(self.live_every.max(1)))
    }

    /// Registers `topic` with every sink.
    pub fn channel(&mut self, topic: &str, schema: &Schema) -> Result<Chan> {
        let mut c = None;
        if let Some(f) = self.file.as_mut() {
            c = Some(f.channel(topic, schema)?);
        }
        if let Some(l) = self.live.as_mut() {
            let lc = l.channel(topic, schema)?;
            debug_assert!(c.is_none_or(|c| c == lc), "sinks register in step");
            c = Some(lc);
        }
        Ok(c.unwrap_or(Chan(0)))
    }

    /// Writes a message of step `k` where its decimation takes it; an error is counted
    /// and kept, never returned (a recorder that cannot write goes on with the CSV).
    pub fn write(&mut self, k: u64, ch: Chan, log_ns: u64, publish_ns: u64, data: &[u8]) {
        if let Some(f) = self.file.as_mut() {
            if k.is_multiple_of(self.file_every.max(1)) {
                if let Err(e) = f.write(ch, log_ns, publish_ns, data) {
                    self.errors += 1;
                    self.error.get_or_insert_with(|| e.to_string());
                }
            }
        }
        if let Some(l) = self.live.as_ref() {
            if k.is_multiple_of(self.live_every.max(1)) {
                l.write(ch, log_ns, data);
            }
        }
    }
}

/// The difference CLOCK_REALTIME - CLOCK_MONOTONIC now (ns): adds to a monotonic stamp
/// to give Unix ns (MCAP's log time).
pub fn unix_offset_ns() -> i128 {
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i128)
        .unwrap_or(0);
    unix - crate::clock::now_ns() as i128
}

/// A read-only memory map of a file (the MCAP readers take a byte slice; a long run's
/// file is not copied onto the heap).
pub struct Mapped {
    ptr: *mut libc::c_void,
    len: usize,
}

impl Mapped {
    /// Maps `path`.
    pub fn open(path: &Path) -> Result<Self> {
        use std::os::fd::AsRawFd;
        let f = File::open(path).map_err(|e| file_err(path, e))?;
        let len = f.metadata().map_err(|e| file_err(path, e))?.len() as usize;
        if len == 0 {
            return Err(file_err(path, "empty file"));
        }
        // SAFETY: a private read-only mapping of a file we opened, checked below; the
        // file is not written while mapped (the caller's own, finished, file).
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ,
                libc::MAP_PRIVATE,
                f.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(file_err(path, std::io::Error::last_os_error()));
        }
        Ok(Self { ptr, len })
    }

    /// The bytes.
    pub fn bytes(&self) -> &[u8] {
        // SAFETY: `ptr` maps `len` readable bytes until drop.
        unsafe { std::slice::from_raw_parts(self.ptr as *const u8, self.len) }
    }
}

impl Drop for Mapped {
    fn drop(&mut self) {
        // SAFETY: unmaps what `open` mapped.
        unsafe {
            libc::munmap(self.ptr, self.len);
        }
    }
}

/// Copies every channel and message of the finished MCAP file `src` into `dst` (channels
/// registered as they first appear); returns the number of messages copied.
pub fn copy_file(src: &Path, dst: &mut McapSink) -> Result<u64> {
    let m = Mapped::open(src)?;
    let mut chans: BTreeMap<u16, Chan> = BTreeMap::new();
    let mut n = 0;
    for msg in mcap::MessageStream::new(m.bytes()).map_err(|e| file_err(src, e))? {
        let msg = msg.map_err(|e| file_err(src, e))?;
        let ch = match chans.get(&msg.channel.id) {
            Some(&c) => c,
            None => {
                let s = msg.channel.schema.as_ref();
                let schema = Schema {
                    name: s.map(|s| s.name.clone()).unwrap_or_default(),
                    encoding: s.map(|s| s.encoding.clone()).unwrap_or_default(),
                    data: Cow::Owned(s.map(|s| s.data.to_vec()).unwrap_or_default()),
                };
                let c = dst.channel(&msg.channel.topic, &schema)?;
                chans.insert(msg.channel.id, c);
                c
            }
        };
        dst.write(ch, msg.log_time, msg.publish_time, &msg.data)?;
        n += 1;
    }
    Ok(n)
}
