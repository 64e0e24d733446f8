//! A simulated slcan (Lawicel) USB-CAN adapter on a pseudo-terminal, like a CANable.
//!
//! A host opens the pty's slave path (`/dev/pts/N`) as it would `/dev/ttyACM0` and speaks the
//! Lawicel ASCII protocol; the adapter carries frames between it and a [`CanBus`] node (the
//! in-process bus the simulated PowerCube lives on). It behaves like the real thing where a
//! driver could be caught out:
//!
//! - every command is answered: CR for success, BEL for failure or a malformed line;
//! - an empty line (a bare CR) runs the previous command again, as the CANable firmware does
//!   (`normaldotcom/canable-fw`, `CDC_Receive_FS`: a CR hands the line buffer to
//!   `slcan_parse_str` with length 0, and the buffer still holds the last command, already
//!   converted; `canable2-fw` has "FIXME: Pressing enter repeats the previous TX"): after a
//!   `t` line it sends that frame onto the bus again; with nothing before it, BEL. With
//!   [`AdapterSettings::empty_line_repeats`] off, an empty line is answered CR and does
//!   nothing, as on a Lawicel CANUSB;
//! - `O`/`L` fail when the channel is already open, `Sn`, `sxxyy` and `Zn` fail while it is
//!   open, `C` always succeeds (CANable firmware), `F` fails while closed;
//! - frames (`t`/`T`/`r`/`R`) are refused with BEL while the channel is closed or listen-only,
//!   and confirmed with `z`/`Z` otherwise;
//! - received frames are forwarded only while the channel is open, time-stamped after `Z1`;
//! - at a bit rate other than the bus's (500 kbit/s unless set otherwise) nothing gets through
//!   either way and the status flags report a bus error, as on a real bus with no acknowledging
//!   node at that rate.
//!
//! The slave end stays open in the adapter for its whole life, so the master never reads EIO
//! when a client closes the port and another opens it later.

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serialport::{SerialPort, TTYPort};
use tiltscan_daemon::transport::{CanBus, CanBusError};
use tiltscan_protocol::slcan::{
    AdapterDecoder, Bitrate, Command, Event, Response, SerialNumber, StatusFlags,
};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tokio::time::{Duration, Instant};

/// What the simulated adapter reports and which bus it is on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdapterSettings {
    /// The bit rate of the bus behind the adapter.
    pub bus_bitrate: Bitrate,
    /// The rate the adapter uses when opened without an `S` command.
    pub default_bitrate: Bitrate,
    /// `V` answer: hardware version.
    pub hardware_version: u8,
    /// `V` answer: software version.
    pub software_version: u8,
    /// `N` answer.
    pub serial: SerialNumber,
    /// An empty line runs the previous command again (CANable firmware; see the module
    /// documentation).
    pub empty_line_repeats: bool,
}

impl Default for AdapterSettings {
    fn default() -> Self {
        Self {
            bus_bitrate: Bitrate::K500,
            default_bitrate: Bitrate::K500,
            hardware_version: 0x10,
            software_version: 0x13,
            serial: SerialNumber::new("SIM1").unwrap_or_else(|| unreachable!("a valid serial")),
            empty_line_repeats: true,
        }
    }
}

/// The adapter could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AdapterError {
    /// Creating or configuring the pseudo-terminal failed.
    #[error("simulated slcan adapter: cannot set up a pseudo-terminal: {0}")]
    Pty(String),
}

/// A running simulated adapter; dropping it stops it.
#[derive(Debug)]
pub struct SlcanAdapter {
    path: String,
    stop: Arc<AtomicBool>,
    task: JoinHandle<Result<(), CanBusError>>,
    threads: Vec<std::thread::JoinHandle<()>>,
    // Held open so that the master never sees EIO between clients.
    _slave: TTYPort,
}

impl SlcanAdapter {
    /// Creates a pty pair and serves the adapter on it, carrying frames to and from `bus`.
    /// Must be called inside a tokio runtime.
    pub fn spawn<B: CanBus + 'static>(
        bus: B,
        settings: AdapterSettings,
    ) -> Result<Self, AdapterError> {
        let pty = |e: serialport::Error| AdapterError::Pty(e.to_string());
        let (mut master, slave) = TTYPort::pair().map_err(pty)?;
        let path = slave
            .name()
            .ok_or_else(|| AdapterError::Pty("the slave has no path".into()))?;
        master.set_timeout(Duration::from_millis(20)).map_err(pty)?;
        let mut reader = master.try_clone_native().map_err(pty)?;
        let mut writer = master;
        let stop = Arc::new(AtomicBool::new(false));
        let (in_tx, in_rx) = mpsc::unbounded_channel::<Vec<u8>>();
        let (out_tx, out_rx) = std::sync::mpsc::channel::<Vec<u8>>();
        let spawn_thread = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.to_string())
                .spawn(f)
                .map_err(|e| AdapterError::Pty(e.to_string()))
        };
        let reader_stop = Arc::clone(&stop);
        let read_thread = spawn_thread(
            "slcan-sim-rx",
            Box::new(move || {
                let mut buf = [0u8; 1024];
                while !reader_stop.load(Ordering::Relaxed) {
                    match reader.read(&mut buf) {
                        Ok(0) => {}
                        Ok(n) => {
                            if in_tx.send(buf[..n].to_vec()).is_err() {
                                return;
                            }
                        }
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                            ) => {}
                        Err(_) => return,
                    }
                }
            }),
        )?;
        // A blocking write stalls only this thread if no client drains the pty.
        let write_thread = spawn_thread(
            "slcan-sim-tx",
            Box::new(move || {
                while let Ok(bytes) = out_rx.recv() {
                    if writer.write_all(&bytes).is_err() {
                        return;
                    }
                }
            }),
        )?;
        let task = tokio::spawn(serve(bus, settings, in_rx, out_tx));
        Ok(Self {
            path,
            stop,
            task,
            threads: vec![read_thread, write_thread],
            _slave: slave,
        })
    }

    /// The path a host opens: the pty's slave, e.g. `/dev/pts/3`.
    pub fn path(&self) -> &str {
        &self.path
    }
}

impl Drop for SlcanAdapter {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Aborting drops the task's sender, which ends the writer thread; the reader notices
        // the flag within its read timeout.
        self.task.abort();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Channel {
    Closed,
    Open,
    ListenOnly,
}

struct Adapter {
    settings: AdapterSettings,
    channel: Channel,
    /// `None` after custom BTR timing, which this bus never matches.
    bitrate: Option<Bitrate>,
    timestamps: bool,
    flags: StatusFlags,
    start: Instant,
    /// The last line that was a command, for an empty line to run again
    /// ([`AdapterSettings::empty_line_repeats`]); `None` at power-on and after a malformed line.
    last: Option<Command>,
}

impl Adapter {
    fn on_bus(&self) -> bool {
        self.bitrate == Some(self.settings.bus_bitrate)
    }

    /// Answers one command; a frame to put on the bus, if any.
    fn command(
        &mut self,
        cmd: Command,
        out: &mut Vec<u8>,
    ) -> Option<tiltscan_protocol::can::CanFrame> {
        let cmd = match cmd {
            Command::Empty if self.settings.empty_line_repeats => match self.last.clone() {
                Some(last) => last,
                None => {
                    Response::Error.encode(out);
                    return None;
                }
            },
            Command::Empty => Command::Empty,
            cmd => {
                self.last = Some(cmd.clone());
                cmd
            }
        };
        let closed = self.channel == Channel::Closed;
        let mut frame = None;
        let response = match cmd {
            Command::Empty => Response::Ok,
            Command::Open | Command::ListenOnly if !closed => Response::Error,
            Command::Open => {
                self.channel = Channel::Open;
                Response::Ok
            }
            Command::ListenOnly => {
                self.channel = Channel::ListenOnly;
                Response::Ok
            }
            Command::Close => {
                self.channel = Channel::Closed;
                Response::Ok
            }
            Command::Bitrate(_) | Command::Btr { .. } | Command::Timestamps(_) if !closed => {
                Response::Error
            }
            Command::Bitrate(b) => {
                self.bitrate = Some(b);
                Response::Ok
            }
            Command::Btr { .. } => {
                self.bitrate = None;
                Response::Ok
            }
            Command::Timestamps(on) => {
                self.timestamps = on;
                Response::Ok
            }
            Command::Transmit(_) if self.channel != Channel::Open => Response::Error,
            Command::Transmit(f) => {
                if self.on_bus() {
                    frame = Some(f);
                } else {
                    // Nobody acknowledges at this rate: the controller sees bus errors.
                    self.flags.0 |= StatusFlags::BUS_ERROR | StatusFlags::ERROR_PASSIVE;
                }
                Response::Transmitted {
                    extended: f.id().is_extended(),
                }
            }
            Command::Version => Response::Version {
                hardware: self.settings.hardware_version,
                software: self.settings.software_version,
            },
            Command::SerialNumber => Response::SerialNumber(self.settings.serial.clone()),
            Command::StatusFlags if closed => Response::Error,
            Command::StatusFlags => {
                // Reading the flags clears them, as on the Lawicel adapters.
                Response::StatusFlags(std::mem::take(&mut self.flags))
            }
        };
        response.encode(out);
        frame
    }
}

async fn serve<B: CanBus>(
    mut bus: B,
    settings: AdapterSettings,
    mut from_host: mpsc::UnboundedReceiver<Vec<u8>>,
    to_host: std::sync::mpsc::Sender<Vec<u8>>,
) -> Result<(), CanBusError> {
    let mut adapter = Adapter {
        bitrate: Some(settings.default_bitrate),
        settings,
        channel: Channel::Closed,
        timestamps: false,
        flags: StatusFlags::default(),
        start: Instant::now(),
        last: None,
    };
    let mut decoder = AdapterDecoder::new();
    let mut events = Vec::new();
    loop {
        tokio::select! {
            bytes = from_host.recv() => {
                let Some(bytes) = bytes else { return Ok(()) };
                decoder.feed(&bytes, &mut events);
                let mut out = Vec::new();
                let mut frames = Vec::new();
                for ev in events.drain(..) {
                    match ev {
                        Event::Decoded(cmd) => frames.extend(adapter.command(cmd, &mut out)),
                        Event::Malformed(_) => {
                            adapter.last = None;
                            Response::Error.encode(&mut out);
                        }
                    }
                }
                for f in &frames {
                    bus.send(f).await?;
                }
                if !out.is_empty() && to_host.send(out).is_err() {
                    return Ok(());
                }
            }
            rx = bus.recv() => {
                let rx = match rx {
                    Ok(rx) => rx,
                    Err(CanBusError::Closed(_)) => return Ok(()),
                    Err(e) => return Err(e),
                };
                if adapter.channel == Channel::Closed || !adapter.on_bus() {
                    continue;
                }
                let timestamp_ms = adapter.timestamps.then(|| {
                    (rx.at.saturating_duration_since(adapter.start).as_millis() % 60_000) as u16
                });
                let line = Response::Frame { frame: rx.frame, timestamp_ms }.to_bytes();
                if to_host.send(line).is_err() {
                    return Ok(());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiltscan_protocol::can::CanFrame;

    fn adapter() -> Adapter {
        Adapter {
            settings: AdapterSettings::default(),
            channel: Channel::Closed,
            bitrate: Some(Bitrate::K500),
            timestamps: false,
            flags: StatusFlags::default(),
            start: Instant::now(),
            last: None,
        }
    }

    fn run(a: &mut Adapter, cmd: Command) -> (Vec<u8>, Option<CanFrame>) {
        let mut out = Vec::new();
        let f = a.command(cmd, &mut out);
        (out, f)
    }

    #[test]
    fn lawicel_answers() {
        let mut a = adapter();
        let frame: CanFrame = "0CB#0A3C".parse().unwrap();
        assert_eq!(run(&mut a, Command::Transmit(frame)).0, b"\x07");
        assert_eq!(run(&mut a, Command::StatusFlags).0, b"\x07");
        assert_eq!(run(&mut a, Command::Bitrate(Bitrate::K500)).0, b"\r");
        assert_eq!(run(&mut a, Command::Version).0, b"V1013\r");
        assert_eq!(run(&mut a, Command::SerialNumber).0, b"NSIM1\r");
        assert_eq!(run(&mut a, Command::Open).0, b"\r");
        assert_eq!(run(&mut a, Command::Open).0, b"\x07");
        assert_eq!(run(&mut a, Command::Bitrate(Bitrate::K250)).0, b"\x07");
        assert_eq!(
            run(&mut a, Command::Transmit(frame)),
            (b"z\r".to_vec(), Some(frame))
        );
        assert_eq!(run(&mut a, Command::StatusFlags).0, b"F00\r");
        assert_eq!(run(&mut a, Command::Close).0, b"\r");
        assert_eq!(run(&mut a, Command::Close).0, b"\r");
        assert_eq!(run(&mut a, Command::ListenOnly).0, b"\r");
        assert_eq!(run(&mut a, Command::Transmit(frame)).0, b"\x07");
    }

    #[test]
    fn an_empty_line_runs_the_last_command_again_as_on_a_canable() {
        let mut a = adapter();
        // Nothing before it: BEL.
        assert_eq!(run(&mut a, Command::Empty), (b"\x07".to_vec(), None));
        run(&mut a, Command::Open);
        let frame: CanFrame = "0CB#0A3C".parse().unwrap();
        run(&mut a, Command::Transmit(frame));
        // The frame again, each time.
        for _ in 0..2 {
            assert_eq!(run(&mut a, Command::Empty), (b"z\r".to_vec(), Some(frame)));
        }
        // After a close, the close again: nothing goes onto the bus.
        run(&mut a, Command::Close);
        assert_eq!(run(&mut a, Command::Empty), (b"\r".to_vec(), None));
        // A Lawicel CANUSB answers CR and does nothing.
        let mut lawicel = adapter();
        lawicel.settings.empty_line_repeats = false;
        run(&mut lawicel, Command::Open);
        run(&mut lawicel, Command::Transmit(frame));
        assert_eq!(run(&mut lawicel, Command::Empty), (b"\r".to_vec(), None));
    }

    #[test]
    fn wrong_bitrate_reaches_nobody() {
        let mut a = adapter();
        run(&mut a, Command::Bitrate(Bitrate::K250));
        run(&mut a, Command::Open);
        let frame: CanFrame = "0CB#0A3C".parse().unwrap();
        assert_eq!(
            run(&mut a, Command::Transmit(frame)),
            (b"z\r".to_vec(), None)
        );
        let (out, _) = run(&mut a, Command::StatusFlags);
        assert_eq!(out, b"FA0\r");
        assert_eq!(run(&mut a, Command::StatusFlags).0, b"F00\r");
    }
}
