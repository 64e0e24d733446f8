//! Finding the CAN bit rate a module runs at, for an slcan URL that names none.
//!
//! The rate is a setting of the module (parameter 0x22), and a module answers nothing at any
//! other: a bus at the wrong rate looks exactly like an unpowered module. With SocketCAN the
//! rate belongs to the interface (`ip link`), so only slcan adapters, which the daemon sets up
//! itself, can be tried at each rate in turn, as the scanner is tried at each baud rate.

use std::time::Duration;

use tiltscan_protocol::powercube::{self, ModuleId, Param, Request};
use tiltscan_protocol::slcan::Bitrate;
use tokio::time::Instant;
use tracing::{debug, info};

use super::HingeError;
use crate::transport::CanBus;
use crate::transport::can::{self, AnyCanBus, CanUrl, bitrate_text};

/// The rates tried, in order: 250 kbit/s (m5api's default, and the PW70's and KTH's), then
/// 500 kbit/s, 1 Mbit/s and 125 kbit/s (the other rates of the PowerCube's baud ids).
pub const SLCAN_RATES: [Bitrate; 4] = [Bitrate::K250, Bitrate::K500, Bitrate::M1, Bitrate::K125];

/// How long one try waits for the version (RobWork's `Cube::ping` waits 100 ms).
const PING_TIMEOUT: Duration = Duration::from_millis(100);
/// Tries per rate: a frame lost at the right rate must not send the search on.
const PING_TRIES: u32 = 2;

/// Opens the bus `url` names. An slcan URL without a rate is tried at each of [`SLCAN_RATES`]
/// until module `module` answers a version read; the bus is returned with the URL it was
/// found at. Any other URL is opened as it is.
pub async fn open_bus(url: &CanUrl, module: ModuleId) -> Result<(AnyCanBus, CanUrl), HingeError> {
    let CanUrl::Slcan {
        path,
        bitrate: None,
    } = url
    else {
        return Ok((can::open(url).await?, url.clone()));
    };
    for rate in SLCAN_RATES {
        let at = CanUrl::Slcan {
            path: path.clone(),
            bitrate: Some(rate),
        };
        let mut bus = match can::open(&at).await {
            Ok(bus) => bus,
            // An adapter that cannot do this rate: the module is not at it either.
            Err(e @ can::CanBusError::Adapter { .. }) => {
                debug!(%e, "slcan adapter refused a rate");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        if answers(&mut bus, module).await? {
            info!(bus = %at, module = module.get(), "hinge module found");
            return Ok((bus, at));
        }
        debug!(bus = %at, module = module.get(), "no answer at this rate");
    }
    Err(HingeError::NotFoundAtAnyRate {
        bus: url.to_string(),
        module,
        rates: SLCAN_RATES
            .iter()
            .map(|&r| bitrate_text(r))
            .collect::<Vec<_>>()
            .join(", "),
    })
}

/// Whether `module` answers a version read on `bus` within [`PING_TRIES`] tries.
async fn answers<B: CanBus>(bus: &mut B, module: ModuleId) -> Result<bool, HingeError> {
    let request = Request::Get(Param::DefVersion);
    let frame = powercube::encode_request(module, &request)?;
    for _ in 0..PING_TRIES {
        let sent = Instant::now();
        bus.send(&frame).await?;
        let deadline = sent + PING_TIMEOUT;
        while let Ok(rx) = tokio::time::timeout_at(deadline, bus.recv()).await {
            let rx = rx?;
            if let Ok((from, reply)) = powercube::decode_reply(&rx.frame)
                && from == module
                && reply.answers(&request)
            {
                return Ok(true);
            }
        }
    }
    Ok(false)
}
