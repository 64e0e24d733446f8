//! What can go wrong with the hinge, each error known as retryable or fatal.

use std::time::Duration;

use tiltscan_protocol::powercube::{Config, EncodeError, Fault, ModuleId, Recovery, State};

use crate::transport::CanBusError;

/// A hinge driver error. Each message is one line naming the cause and what to check.
///
/// [`HingeError::is_retryable`] tells a capture whether [`super::Hinge::recover`] (reset and
/// re-home if needed) and a retry can help, or whether a person must act (E-stop, power fault, settings).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HingeError {
    /// The CAN bus failed.
    #[error("hinge: {0}")]
    Bus(#[from] CanBusError),
    /// A request went unanswered through every retry.
    #[error(
        "hinge module {module} on {bus}: no reply to {request} after {tries} tries (check that \
         the module is powered, the CAN bit rate and module id are right, the bus is terminated, \
         and config flag DISABLE_ACK is not set)"
    )]
    NoReply {
        /// The bus.
        bus: String,
        /// The module.
        module: ModuleId,
        /// The request, for the message.
        request: String,
        /// Tries made.
        tries: u32,
    },
    /// An slcan URL without a rate, and the module answered at none of those tried.
    #[error(
        "hinge module {module} on {bus}: no answer at any of {rates} (check that the module is \
         powered, the module id is right and the bus is terminated; give the rate as \
         {bus}@RATE if the module is set to another)"
    )]
    NotFoundAtAnyRate {
        /// The bus, as given.
        bus: String,
        /// The module.
        module: ModuleId,
        /// The rates tried.
        rates: String,
    },
    /// The config word has flags this driver was told to refuse.
    #[error(
        "hinge module {module}: config word 0x39 has {hazards} set, which the driver refuses \
         (let it repair them, or clear them with the vendor tool)"
    )]
    ConfigHazard {
        /// The module.
        module: ModuleId,
        /// The offending flags.
        hazards: Config,
    },
    /// Writing the repaired config word did not take.
    #[error(
        "hinge module {module}: wrote config {wanted} but it reads back {found}; clear \
         DISABLE_ACK, SYNC_MOTION and WATCHDOG_ENABLE with the vendor tool"
    )]
    ConfigRepairFailed {
        /// The module.
        module: ModuleId,
        /// What was written.
        wanted: Config,
        /// What it reads back.
        found: Config,
    },
    /// The motor voltage is off: the emergency stop is pressed or the motor supply failed.
    #[error(
        "hinge module {module}: E-stop: motor voltage below minimum (state {state}); release the \
         emergency stop and check the motor supply, then start again"
    )]
    EStop {
        /// The module.
        module: ModuleId,
        /// Its state word.
        state: State,
    },
    /// A servo-amplifier fault that only a power cycle clears.
    #[error("hinge module {module}: {cause} (state {state}); switch the module off and on")]
    PowerFault {
        /// The module.
        module: ModuleId,
        /// The cause.
        cause: Fault,
        /// Its state word.
        state: State,
    },
    /// The hinge went past its hard limit.
    #[error(
        "hinge module {module}: beyond the hard limit (state {state}); move it back by hand as \
         the module's manual describes"
    )]
    BeyondHardLimit {
        /// The module.
        module: ModuleId,
        /// Its state word.
        state: State,
    },
    /// Resets did not clear the error.
    #[error(
        "hinge module {module}: still not ready after {tries} resets (state {state}); check the \
         module's status LED and power-cycle it"
    )]
    ResetFailed {
        /// The module.
        module: ModuleId,
        /// Resets tried.
        tries: u32,
        /// The state after the last.
        state: State,
    },
    /// The module stopped in a state a reset clears (ERROR, HALTED, BEYOND_SOFT ...).
    #[error("hinge module {module}: {fault} (state {state}); a reset clears it")]
    Fault {
        /// The module.
        module: ModuleId,
        /// The main fault.
        fault: Fault,
        /// Its state word.
        state: State,
    },
    /// The following error exceeded its limit.
    #[error(
        "hinge module {module}: following error (state {state}): the hinge is blocked or the \
         acceleration too high; check for obstructions or lower the ramp acceleration"
    )]
    FollowingError {
        /// The module.
        module: ModuleId,
        /// Its state word.
        state: State,
    },
    /// The module is not homed (it refuses motion).
    #[error("hinge module {module}: not homed (state {state}); home it first")]
    NotHomed {
        /// The module.
        module: ModuleId,
        /// Its state word.
        state: State,
    },
    /// Homing did not finish in time.
    #[error(
        "hinge module {module}: homing did not finish within {timeout:?} (state {state}); check \
         the home switch and that nothing blocks the hinge"
    )]
    HomingTimeout {
        /// The module.
        module: ModuleId,
        /// The limit.
        timeout: Duration,
        /// The last state read.
        state: State,
    },
    /// A move did not finish in time.
    #[error(
        "hinge module {module}: move to {target:.4} rad not finished within {timeout:?} (at \
         {position:.4} rad); check for obstructions and the ramp settings"
    )]
    MoveTimeout {
        /// The module.
        module: ModuleId,
        /// Target.
        target: f32,
        /// Last position read.
        position: f32,
        /// The limit.
        timeout: Duration,
    },
    /// The module came to rest away from the target.
    #[error(
        "hinge module {module}: stopped at {position:.4} rad, {:.3}° off the target {target:.4} \
         rad (tolerance {:.3}°); check for obstructions and the soft limits{}",
        (position - target).abs().to_degrees(),
        tolerance.to_degrees(),
        off_target_hint(*position, *target)
    )]
    OffTarget {
        /// The module.
        module: ModuleId,
        /// Target.
        target: f32,
        /// Where it stopped.
        position: f32,
        /// How far from the target a move may end, rad ([`crate::hinge::HingeConfig::tolerance`]).
        tolerance: f32,
    },
    /// A target outside the soft limits.
    #[error(
        "hinge: target {target:.4} rad is outside the soft limits [{min:.4}, {max:.4}] rad; \
         choose a pitch range inside them"
    )]
    OutsideLimits {
        /// Target.
        target: f32,
        /// Lower limit.
        min: f32,
        /// Upper limit.
        max: f32,
    },
    /// Soft limits asked for that reach beyond the module's own (its configured defaults,
    /// parameters 0x03/0x04): the driver narrows the module's limits, never widens them.
    #[error(
        "hinge module {module}: soft limits {:.2}°..{:.2}° reach beyond the module's own \
         {:.2}°..{:.2}° (parameters 0x03/0x04); choose limits within them, or change the \
         module's configuration with the PowerCube tools",
        min.to_degrees(), max.to_degrees(), module_min.to_degrees(), module_max.to_degrees()
    )]
    LimitsBeyondModule {
        /// The module.
        module: ModuleId,
        /// Lower limit asked for, rad.
        min: f32,
        /// Upper limit asked for, rad.
        max: f32,
        /// The module's lower limit, rad.
        module_min: f32,
        /// The module's upper limit, rad.
        module_max: f32,
    },
    /// A velocity above the module's maximum.
    #[error("hinge: velocity {velocity:.4} rad/s exceeds the module's maximum {max:.4} rad/s")]
    TooFast {
        /// Asked.
        velocity: f32,
        /// Allowed.
        max: f32,
    },
    /// A driver setting that cannot work.
    #[error("hinge settings: {0}")]
    BadSetting(String),
    /// A reply that matched its request but not its layout: a bug in this driver or the
    /// protocol crate.
    #[error("hinge driver bug: unexpected reply {0}")]
    UnexpectedReply(String),
    /// The driver built a request the protocol refuses: a bug in this driver.
    #[error("hinge driver bug: {0}")]
    Encode(#[from] EncodeError),
}

/// The end of [`HingeError::OffTarget`]'s message: raising the tolerance is offered only when
/// a tolerance the daemon accepts would cover the offset.
fn off_target_hint(position: f32, target: f32) -> &'static str {
    if f64::from((position - target).abs()).to_degrees() <= crate::hinge::MAX_TOLERANCE_DEG {
        ", and if it always comes to rest about this close, raise the tolerance \
         (hinge.tolerance_deg, --hinge-tolerance)"
    } else {
        ""
    }
}

impl HingeError {
    /// Whether a reset (and a homing run if needed) and a retry may help, as opposed to a person having to act.
    pub fn is_retryable(&self) -> bool {
        match self {
            Self::Bus(CanBusError::Serial(e)) => e.is_retryable(),
            Self::Bus(_) => false,
            Self::NoReply { .. }
            | Self::Fault { .. }
            | Self::FollowingError { .. }
            | Self::NotHomed { .. }
            | Self::HomingTimeout { .. }
            | Self::MoveTimeout { .. }
            | Self::OffTarget { .. } => true,
            Self::ConfigHazard { .. }
            | Self::NotFoundAtAnyRate { .. }
            | Self::ConfigRepairFailed { .. }
            | Self::EStop { .. }
            | Self::PowerFault { .. }
            | Self::BeyondHardLimit { .. }
            | Self::ResetFailed { .. }
            | Self::OutsideLimits { .. }
            | Self::LimitsBeyondModule { .. }
            | Self::TooFast { .. }
            | Self::BadSetting(_)
            | Self::UnexpectedReply(_)
            | Self::Encode(_) => false,
        }
    }

    /// Whether a person must act before the hinge can work again.
    pub fn is_fatal(&self) -> bool {
        !self.is_retryable()
    }
}

/// The error a state word stands for, or `None` if the module is fine (homed or not).
pub fn classify(module: ModuleId, state: State) -> Option<HingeError> {
    let recovery = state.recovery()?;
    Some(match recovery {
        Recovery::PowerCycle => HingeError::PowerFault {
            module,
            cause: state
                .faults()
                .find(|f| f.recovery() == Recovery::PowerCycle && *f != Fault::PowerFault)
                .unwrap_or(Fault::PowerFault),
            state,
        },
        Recovery::Manual => HingeError::BeyondHardLimit { module, state },
        Recovery::ResetAfterPowerReturns => HingeError::EStop { module, state },
        Recovery::Reset if state.contains(State::TOW_ERROR) => {
            HingeError::FollowingError { module, state }
        }
        Recovery::Reset => HingeError::Fault {
            module,
            // The most telling bit: a soft-limit stop says more than the ERROR it comes with.
            fault: [Fault::BeyondSoftLimit, Fault::CommError, Fault::Halted]
                .into_iter()
                .find(|f| state.contains(f.flag()))
                .unwrap_or(Fault::Error),
            state,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id() -> ModuleId {
        ModuleId::new(11).unwrap()
    }

    #[test]
    fn off_target_offers_a_wider_tolerance_only_when_one_would_do() {
        let off = |position| {
            HingeError::OffTarget {
                module: id(),
                target: 0.3,
                position,
                tolerance: 0.002,
            }
            .to_string()
        };
        // 0.229° off: a tolerance up to 2° would cover it.
        assert!(off(0.304).contains("raise the tolerance"), "{}", off(0.304));
        // 5.7° off: no tolerance the daemon takes would; look for what stopped it.
        let far = off(0.4);
        assert!(
            far.ends_with(
                "5.730° off the target 0.3000 rad (tolerance 0.115°); check for \
                           obstructions and the soft limits"
            ),
            "{far}"
        );
    }

    #[test]
    fn states_classify_as_the_reference_says() {
        assert!(classify(id(), State::HOME_OK | State::RAMP_END).is_none());
        assert!(classify(id(), State::empty()).is_none());
        let e = classify(id(), State::ERROR | State::POWERFAULT | State::POW_VOLT_ERR).unwrap();
        assert!(matches!(e, HingeError::EStop { .. }) && e.is_fatal(), "{e}");
        assert!(e.to_string().contains("emergency stop"));
        let e = classify(id(), State::ERROR | State::POWERFAULT | State::POW_FET_TEMP).unwrap();
        assert!(
            matches!(
                e,
                HingeError::PowerFault {
                    cause: Fault::FetTemperature,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.is_fatal());
        let e = classify(id(), State::ERROR | State::TOW_ERROR).unwrap();
        assert!(matches!(e, HingeError::FollowingError { .. }) && e.is_retryable());
        let e = classify(id(), State::ERROR | State::BEYOND_SOFT).unwrap();
        assert!(matches!(
            e,
            HingeError::Fault {
                fault: Fault::BeyondSoftLimit,
                ..
            }
        ));
        let e = classify(id(), State::HALTED).unwrap();
        assert!(matches!(
            e,
            HingeError::Fault {
                fault: Fault::Halted,
                ..
            }
        ));
        let e = classify(id(), State::ERROR | State::BEYOND_HARD).unwrap();
        assert!(matches!(e, HingeError::BeyondHardLimit { .. }) && e.is_fatal());
    }

    #[test]
    fn messages_are_one_line() {
        let e = HingeError::NoReply {
            bus: "slcan:/dev/pts/3".into(),
            module: id(),
            request: "GET ActPos".into(),
            tries: 4,
        };
        let text = e.to_string();
        assert!(!text.contains('\n') && text.contains("bit rate"), "{text}");
    }
}
