//! A real serial port (or a pseudo-terminal) through the `serialport` crate.
//!
//! A blocking reader thread owns a clone of the port and forwards what it reads, time-stamped,
//! through a channel; writes are single `write_all` calls of a whole telegram (at most a few
//! dozen bytes, which the kernel buffers at once), so they do not need a thread of their own.

use std::io::{self, Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use serialport::{ClearBuffer, SerialPort, TTYPort};
use tokio::sync::mpsc;
use tokio::time::Instant;

use super::{RxChunk, SerialLink};

/// How long the reader thread blocks in one read before it checks whether to stop: what
/// dropping a link can take, and (as wake-ups of an idle line) all it costs when nothing comes.
const READ_POLL: Duration = Duration::from_millis(100);
/// Chunks buffered between the reader thread and the driver: a few seconds at 500 kBd.
const CHANNEL_DEPTH: usize = 4096;

/// A serial-line error, naming the device.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SerialError {
    /// The device could not be opened.
    #[error(
        "cannot open {path}: {detail} (check the path, that no other program holds the port, \
         and that this user may open it, e.g. is in the `dialout` group)"
    )]
    Open {
        /// The device path.
        path: String,
        /// What the OS said.
        detail: String,
    },
    /// The adapter refused a line rate, or silently applied another one.
    #[error(
        "{path}: the adapter does not support {requested} baud ({detail}); 500000 baud needs an \
         RS-422 adapter whose driver takes custom rates"
    )]
    BaudRejected {
        /// The device path.
        path: String,
        /// The rate asked for.
        requested: u32,
        /// What went wrong: the OS error, or the rate actually set.
        detail: String,
    },
    /// Reading or writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The device path.
        path: String,
        /// The underlying error.
        source: io::Error,
    },
    /// The device went away (unplugged adapter, closed pseudo-terminal).
    #[error("{path}: the device was disconnected")]
    Disconnected {
        /// The device path.
        path: String,
    },
}

impl SerialError {
    /// Whether trying again later can help (a transient I/O error), as opposed to a
    /// configuration problem the user must fix.
    pub fn is_retryable(&self) -> bool {
        matches!(self, Self::Io { .. })
    }
}

/// A serial port opened for a driver.
#[derive(Debug)]
pub struct SerialPortLink {
    path: String,
    port: TTYPort,
    baud: u32,
    rx: mpsc::Receiver<Result<RxChunk, io::Error>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
}

impl SerialPortLink {
    /// Opens `path` at `baud`, 8N1, no flow control, exclusively (a second daemon on the same
    /// port fails here instead of stealing bytes). Must be called inside a tokio runtime.
    pub fn open(path: &str, baud: u32) -> Result<Self, SerialError> {
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(READ_POLL)
            .open_native()
            .map_err(|e| SerialError::Open {
                path: path.to_string(),
                detail: e.to_string(),
            })?;
        Self::from_port(path, port, baud)
    }

    /// Wraps an already open port (e.g. one end of [`TTYPort::pair`]).
    pub fn from_port(path: &str, mut port: TTYPort, baud: u32) -> Result<Self, SerialError> {
        let io_err = |source| SerialError::Io {
            path: path.to_string(),
            source,
        };
        port.set_timeout(READ_POLL)
            .map_err(|e| io_err(io::Error::other(e)))?;
        let mut link_baud = baud;
        apply_baud(path, &mut port, baud, &mut link_baud)?;
        let reader_port = port
            .try_clone_native()
            .map_err(|e| io_err(io::Error::other(e)))?;
        let (tx, rx) = mpsc::channel(CHANNEL_DEPTH);
        let stop = Arc::new(AtomicBool::new(false));
        let reader = std::thread::Builder::new()
            // Thread names are cut at 15 bytes: `rx ttyUSB0`, `rx pts/3` in `top -H`.
            .name(format!("rx {}", path.trim_start_matches("/dev/")))
            .spawn({
                let stop = Arc::clone(&stop);
                move || read_loop(reader_port, &tx, &stop)
            })
            .map_err(io_err)?;
        Ok(Self {
            path: path.to_string(),
            port,
            baud: link_baud,
            rx,
            stop,
            reader: Some(reader),
        })
    }
}

fn apply_baud(
    path: &str,
    port: &mut TTYPort,
    baud: u32,
    current: &mut u32,
) -> Result<(), SerialError> {
    let rejected = |detail: String| SerialError::BaudRejected {
        path: path.to_string(),
        requested: baud,
        detail,
    };
    port.set_baud_rate(baud)
        .map_err(|e| rejected(e.to_string()))?;
    // Some drivers accept any rate and quietly pick the nearest one they can make.
    let actual = port.baud_rate().map_err(|e| rejected(e.to_string()))?;
    if actual != baud {
        return Err(rejected(format!(
            "the port reports {actual} baud after setting it"
        )));
    }
    *current = baud;
    Ok(())
}

fn read_loop(mut port: TTYPort, tx: &mpsc::Sender<Result<RxChunk, io::Error>>, stop: &AtomicBool) {
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        match port.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => {
                let chunk = RxChunk {
                    bytes: buf[..n].to_vec(),
                    at: Instant::now(),
                };
                if tx.blocking_send(Ok(chunk)).is_err() {
                    return;
                }
            }
            Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => {
                let _ = tx.blocking_send(Err(e));
                return;
            }
        }
    }
}

impl Drop for SerialPortLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // The reader wakes within READ_POLL; joining keeps the port from outliving the link.
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}

impl SerialLink for SerialPortLink {
    async fn send(&mut self, bytes: &[u8]) -> Result<(), SerialError> {
        // No tcdrain here: it would block the executor for the whole transmission; the
        // kernel sends the buffered bytes back to back. `set_baud` drains first.
        self.port
            .write_all(bytes)
            .map_err(|source| SerialError::Io {
                path: self.path.clone(),
                source,
            })
    }

    async fn recv(&mut self) -> Result<RxChunk, SerialError> {
        match self.rx.recv().await {
            Some(Ok(chunk)) => Ok(chunk),
            // A vanished USB adapter or a closed pty master shows as a hang-up (serialport's
            // BrokenPipe) or as EIO.
            Some(Err(e))
                if e.kind() == io::ErrorKind::BrokenPipe || e.raw_os_error() == Some(5) =>
            {
                Err(SerialError::Disconnected {
                    path: self.path.clone(),
                })
            }
            Some(Err(source)) => Err(SerialError::Io {
                path: self.path.clone(),
                source,
            }),
            None => Err(SerialError::Disconnected {
                path: self.path.clone(),
            }),
        }
    }

    async fn set_baud(&mut self, baud: u32) -> Result<(), SerialError> {
        // Whatever is still queued must leave at the old rate.
        self.port.flush().map_err(|source| SerialError::Io {
            path: self.path.clone(),
            source,
        })?;
        let mut current = self.baud;
        let result = apply_baud(&self.path, &mut self.port, baud, &mut current);
        self.baud = current;
        result
    }

    fn baud(&self) -> u32 {
        self.baud
    }

    async fn clear_input(&mut self) -> Result<(), SerialError> {
        self.port
            .clear(ClearBuffer::Input)
            .map_err(|e| SerialError::Io {
                path: self.path.clone(),
                source: io::Error::other(e),
            })?;
        while let Ok(item) = self.rx.try_recv() {
            if let Err(source) = item {
                return Err(SerialError::Io {
                    path: self.path.clone(),
                    source,
                });
            }
        }
        Ok(())
    }

    fn name(&self) -> &str {
        &self.path
    }
}
