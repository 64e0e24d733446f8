//! CAN transports: the in-process bus, slcan over a pseudo-terminal, URL parsing, SocketCAN.

use std::io::{Read, Write};
use std::time::Duration;

use serialport::{SerialPort, TTYPort};
#[cfg(feature = "hardware-tests")]
use tiltscan_daemon::transport::can::AnyCanBus;
use tiltscan_daemon::transport::can::{SlcanBus, SocketCanBus};
use tiltscan_daemon::transport::{CanBus, CanBusError, CanUrl, InProcessBus, SerialPortLink};
use tiltscan_protocol::can::{CanFrame, CanId};
use tiltscan_protocol::slcan::{AdapterDecoder, Bitrate, Command, Event, Response};

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(CanId::standard(id).unwrap(), data).unwrap()
}

#[tokio::test(start_paused = true)]
async fn in_process_frames_reach_every_other_node_in_order() {
    let bus = InProcessBus::new();
    let mut a = bus.node("a");
    let mut b = bus.node("b");
    let mut c = bus.node("c");
    a.send(&frame(0x0EB, &[1])).await.unwrap();
    a.send(&frame(0x0EB, &[2])).await.unwrap();
    b.send(&frame(0x0AB, &[3])).await.unwrap();
    assert_eq!(b.recv().await.unwrap().frame, frame(0x0EB, &[1]));
    assert_eq!(b.recv().await.unwrap().frame, frame(0x0EB, &[2]));
    for expected in [frame(0x0EB, &[1]), frame(0x0EB, &[2]), frame(0x0AB, &[3])] {
        assert_eq!(c.recv().await.unwrap().frame, expected);
    }
    // A sender never hears itself.
    assert_eq!(a.recv().await.unwrap().frame, frame(0x0AB, &[3]));
    assert!(
        tokio::time::timeout(Duration::from_millis(10), a.recv())
            .await
            .is_err()
    );
    drop(c);
    a.send(&frame(0x0EB, &[4])).await.unwrap();
    assert_eq!(b.recv().await.unwrap().frame, frame(0x0EB, &[4]));
}

#[test]
fn bus_urls() {
    assert_eq!(
        "socketcan:can0".parse::<CanUrl>().unwrap(),
        CanUrl::SocketCan("can0".into())
    );
    assert_eq!(
        "slcan:/dev/ttyACM0".parse::<CanUrl>().unwrap(),
        CanUrl::Slcan {
            path: "/dev/ttyACM0".into(),
            bitrate: None
        }
    );
    assert_eq!(
        "slcan:/dev/pts/3@250k".parse::<CanUrl>().unwrap(),
        CanUrl::Slcan {
            path: "/dev/pts/3".into(),
            bitrate: Some(Bitrate::K250)
        }
    );
    assert_eq!(
        "slcan:/dev/x@1M".parse::<CanUrl>().unwrap(),
        CanUrl::Slcan {
            path: "/dev/x".into(),
            bitrate: Some(Bitrate::M1)
        }
    );
    // Printed as written, with the rate as URLs spell it.
    for url in [
        "socketcan:can0",
        "slcan:/dev/ttyACM0",
        "slcan:/dev/x@1M",
        "slcan:/dev/x@125k",
    ] {
        assert_eq!(url.parse::<CanUrl>().unwrap().to_string(), url);
    }
    for bad in [
        "can0",
        "slcan:",
        "slcan:/dev/x@300k",
        "socketcan:",
        "tcp:1.2.3.4",
    ] {
        let err = bad.parse::<CanUrl>().unwrap_err();
        assert!(matches!(err, CanBusError::BadUrl(_)), "{bad}");
        assert!(err.to_string().contains("slcan:/dev/ttyACM0"), "{err}");
    }
}

/// A scripted slcan adapter on the master side of a pty: answers set-up commands (`C` with
/// `close_answer`), records transmitted frames, and sends one frame of its own once the channel
/// is open.
fn adapter(
    mut master: TTYPort,
    refuse_bitrate: bool,
    close_answer: &'static [u8],
) -> std::thread::JoinHandle<Vec<Command>> {
    std::thread::spawn(move || {
        master.set_timeout(Duration::from_millis(50)).unwrap();
        let mut dec = AdapterDecoder::new();
        let mut seen = Vec::new();
        let mut events = Vec::new();
        let mut buf = [0u8; 256];
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while std::time::Instant::now() < deadline {
            let n = match master.read(&mut buf) {
                Ok(n) => n,
                Err(_) => continue,
            };
            dec.feed(&buf[..n], &mut events);
            for ev in events.drain(..) {
                let Event::Decoded(cmd) = ev else { continue };
                let reply = match &cmd {
                    Command::Bitrate(_) if refuse_bitrate => Response::Error.to_bytes(),
                    Command::Transmit(_) => Response::Transmitted { extended: false }.to_bytes(),
                    Command::Close => close_answer.to_vec(),
                    _ => Response::Ok.to_bytes(),
                };
                master.write_all(&reply).unwrap();
                if cmd == Command::Open {
                    let rx = Response::Frame {
                        frame: frame(0x0AB, &[0x08, 0x27, 1, 2, 3, 4]),
                        timestamp_ms: None,
                    };
                    master.write_all(&rx.to_bytes()).unwrap();
                }
                let done = matches!(cmd, Command::Transmit(_));
                seen.push(cmd);
                if done {
                    return seen;
                }
            }
        }
        seen
    })
}

#[tokio::test]
async fn slcan_sets_up_the_adapter_and_carries_frames() {
    let (master, slave) = TTYPort::pair().unwrap();
    let name = slave.name().unwrap();
    let script = adapter(master, false, b"\r");
    let link = SerialPortLink::from_port(&name, slave, 115_200).unwrap();
    let mut bus = SlcanBus::open(link, Bitrate::K500).await.unwrap();
    let rx = tokio::time::timeout(Duration::from_secs(2), bus.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(rx.frame, frame(0x0AB, &[0x08, 0x27, 1, 2, 3, 4]));
    bus.send(&frame(0x0EB, &[0x0A, 0x27])).await.unwrap();
    let seen = tokio::task::spawn_blocking(move || script.join().unwrap())
        .await
        .unwrap();
    assert_eq!(
        seen,
        [
            Command::Close,
            Command::Close,
            Command::Bitrate(Bitrate::K500),
            Command::Open,
            Command::Transmit(frame(0x0EB, &[0x0A, 0x27]))
        ]
    );
}

#[tokio::test]
async fn slcan_set_up_survives_a_half_line_before_an_answer() {
    // The adapter's answer to `C` is the start of a frame line that never ends (traffic cut
    // off by the close): the CR answering `S6` must still read as an answer.
    let (master, slave) = TTYPort::pair().unwrap();
    let name = slave.name().unwrap();
    let script = adapter(master, false, b"t0AB80102");
    let link = SerialPortLink::from_port(&name, slave, 115_200).unwrap();
    let mut bus = SlcanBus::open(link, Bitrate::K500).await.unwrap();
    bus.send(&frame(0x0EB, &[0x0A, 0x27])).await.unwrap();
    let seen = tokio::task::spawn_blocking(move || script.join().unwrap())
        .await
        .unwrap();
    assert!(seen.contains(&Command::Open), "{seen:?}");
}

#[tokio::test]
async fn slcan_refusal_is_a_clear_error() {
    let (master, slave) = TTYPort::pair().unwrap();
    let name = slave.name().unwrap();
    let _script = adapter(master, true, b"\r");
    let link = SerialPortLink::from_port(&name, slave, 115_200).unwrap();
    let err = SlcanBus::open(link, Bitrate::K500).await.unwrap_err();
    assert!(err.to_string().contains("refused `S6"), "{err}");
}

#[tokio::test]
async fn a_missing_socketcan_interface_is_named() {
    let err = SocketCanBus::open("tiltscan-no0").unwrap_err();
    assert!(err.to_string().contains("tiltscan-no0"), "{err}");
    let url: CanUrl = "socketcan:tiltscan-no0".parse().unwrap();
    assert!(matches!(
        tiltscan_daemon::transport::can::open(&url).await,
        Err(CanBusError::SocketCan { .. })
    ));
}

/// Opt-in: needs a kernel with CAN and an interface, e.g.
/// `ip link add dev vcan0 type vcan && ip link set up vcan0`, then
/// `TILTSCAN_TEST_CAN=vcan0 cargo test -p tiltscan-daemon --features hardware-tests`.
#[cfg(feature = "hardware-tests")]
#[tokio::test]
async fn socketcan_loopback_on_a_real_interface() {
    let Ok(iface) = std::env::var("TILTSCAN_TEST_CAN") else {
        panic!("set TILTSCAN_TEST_CAN to a CAN interface (e.g. vcan0) for the hardware tests");
    };
    let url: CanUrl = format!("socketcan:{iface}").parse().unwrap();
    let mut a = tiltscan_daemon::transport::can::open(&url).await.unwrap();
    let mut b = tiltscan_daemon::transport::can::open(&url).await.unwrap();
    assert!(matches!(a, AnyCanBus::SocketCan(_)));
    a.send(&frame(0x0EB, &[1, 2, 3])).await.unwrap();
    let rx = tokio::time::timeout(Duration::from_secs(2), b.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(rx.frame, frame(0x0EB, &[1, 2, 3]));
}
