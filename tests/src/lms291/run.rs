//! The device task: timing, streaming, pacing and faults around the [`Lms291`] logic.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_daemon::transport::RxChunk;
use tiltscan_protocol::scene::geometry::ScanField;
use tiltscan_protocol::sick::{
    ACK, BaudRate, Deframer, DeviceRequest, Event, MeasuredValues, NAK, PartialScan,
    RealTimeIndices, Reply, ReplyTelegram, ScanInfo, StatusByte, ValuesRequest,
};
use tokio::time::{Instant, sleep_until};

use super::device::{Action, Lms291, Mode};
use super::fault::{Fault, FaultKind, Trigger};
use super::measure::{BeamTruth, Measurer, sensing_range_m};
use super::{
    DevicePort, Lms291Config, MAX_REQUEST_GAP, MIRROR_PERIOD, ScanTruth, TruthLog, TurnTruth,
};
use crate::line::byte_time;
use crate::pitch::PitchSource;
use crate::world::Scene;

/// A turn this far in the past when the task gets to it is not measured.
const LATE_TURN: Duration = Duration::from_millis(200);

/// What one mirror turn measured.
struct Turn {
    n: u64,
    end: Instant,
    pitch: f64,
    /// (value index, raw word, truth), for the values this turn measured.
    values: Vec<(u16, u16, BeamTruth)>,
}

/// Which scan a turn belongs to.
#[derive(Clone, Copy, PartialEq)]
enum Output {
    Complete,
    Partial,
}

struct Sim<P> {
    port: P,
    dev: Lms291,
    cfg: Lms291Config,
    scene: Arc<Scene>,
    pitch: Arc<dyn PitchSource>,
    truth: TruthLog,
    noise_rng: Xoshiro256PlusPlus,
    fault_rng: Xoshiro256PlusPlus,
    start: Instant,
    /// Power is off until then.
    power_off_until: Option<Instant>,
    /// Booting: the power-on string goes out then; input is ignored until it has.
    ready_at: Option<Instant>,
    /// Turn `n` ends at `mirror_t0 + (n + 1) · period`.
    mirror_t0: Instant,
    next_turn: u64,
    deframer: Deframer,
    last_rx: Instant,
    pending_baud: Option<BaudRate>,
    reset_pending: bool,
    delayed: Option<(Instant, ReplyTelegram)>,
    one_shot: Option<ValuesRequest>,
    /// Scans whose measurement began before this are not streamed (pause after the A0).
    stream_from: Instant,
    line_free_at_scan_start: bool,
    turns: VecDeque<Turn>,
    scans_completed: u64,
    telegrams_sent: u64,
    faults: Vec<(Fault, bool)>,
    garbage: Option<(Instant, Option<Duration>, usize)>,
    corrupt_fraction: f64,
    drop_fraction: f64,
    stalled_until: Option<Option<Instant>>,
    /// A status fault for a while: when it ends, and the status byte to go back to.
    status_until: Option<(Instant, StatusByte)>,
    stuck_baud: Option<u32>,
}

/// Runs the simulated LMS291 on `port` until the port closes. Time is tokio's.
pub async fn run<P: DevicePort>(
    port: P,
    scene: Arc<Scene>,
    pitch: Arc<dyn PitchSource>,
    cfg: Lms291Config,
    truth: TruthLog,
) {
    let now = Instant::now();
    let faults = cfg.faults.iter().map(|f| (*f, false)).collect();
    let mut sim = Sim {
        port,
        dev: Lms291::new(cfg.address),
        noise_rng: Xoshiro256PlusPlus::seed_from_u64(cfg.seed),
        fault_rng: Xoshiro256PlusPlus::seed_from_u64(cfg.seed ^ 0x5EED_FA17),
        cfg,
        scene,
        pitch,
        truth,
        start: now,
        power_off_until: None,
        ready_at: None,
        mirror_t0: now,
        next_turn: 0,
        deframer: Deframer::new(),
        last_rx: now,
        pending_baud: None,
        reset_pending: false,
        delayed: None,
        one_shot: None,
        stream_from: now,
        line_free_at_scan_start: true,
        turns: VecDeque::new(),
        scans_completed: 0,
        telegrams_sent: 0,
        faults,
        garbage: None,
        corrupt_fraction: 0.0,
        drop_fraction: 0.0,
        stalled_until: None,
        status_until: None,
        stuck_baud: None,
    };
    sim.dev.quirks = sim.cfg.quirks;
    sim.fire_faults(now);
    sim.power_up(now);
    if let Some(b) = sim.cfg.left_at_baud {
        // Booted long ago: the power-on string went out then, and a host switched the rate.
        sim.ready_at = None;
        sim.dev.baud = b;
        sim.port.set_baud(b.bits_per_second());
    }
    loop {
        let wake = sim.next_wake();
        tokio::select! {
            chunk = sim.port.recv() => match chunk {
                Some(c) => sim.on_rx(&c),
                None => return,
            },
            () = sleep_until(wake) => sim.on_timer(Instant::now()),
        }
    }
}

impl<P: DevicePort> Sim<P> {
    fn powered(&self) -> bool {
        self.power_off_until.is_none()
    }

    fn stalled(&self, now: Instant) -> bool {
        match self.stalled_until {
            Some(None) => true,
            Some(Some(t)) => now < t,
            None => false,
        }
    }

    fn power_up(&mut self, now: Instant) {
        self.power_off_until = None;
        self.dev.boot();
        if let Some(b) = self.stuck_baud {
            self.port.set_baud(b);
        } else {
            self.port.set_baud(self.dev.baud.bits_per_second());
        }
        self.mirror_t0 = now;
        self.next_turn = 0;
        self.turns.clear();
        self.scans_completed = 0;
        self.ready_at = Some(now + self.cfg.power_on_delay);
    }

    fn power_down(&mut self, off: Duration, now: Instant) {
        self.port.abort_tx(now);
        self.power_off_until = Some(now + off);
        self.ready_at = None;
        self.deframer = Deframer::new();
        self.pending_baud = None;
        self.reset_pending = false;
        self.delayed = None;
        self.one_shot = None;
        self.turns.clear();
    }

    fn next_wake(&self) -> Instant {
        let mut t = self.start + Duration::from_secs(3600 * 24 * 365);
        let mut at = |x: Instant| t = t.min(x);
        if let Some(off) = self.power_off_until {
            at(off);
        } else if let Some(r) = self.ready_at {
            at(r);
        } else {
            at(self.turn_end(self.next_turn));
        }
        if self.pending_baud.is_some() || self.reset_pending {
            at(self.port.tx_idle_at());
        }
        if let Some((d, _)) = &self.delayed {
            at(*d);
        }
        if let Some((g, _, _)) = self.garbage {
            at(g);
        }
        if let Some(Some(s)) = self.stalled_until {
            at(s);
        }
        if let Some((s, _)) = self.status_until {
            at(s);
        }
        for (f, fired) in &self.faults {
            if let (false, Trigger::At(d)) = (fired, f.when) {
                at(self.start + d);
            }
        }
        t
    }

    fn turn_end(&self, n: u64) -> Instant {
        self.mirror_t0 + MIRROR_PERIOD * (n as u32 + 1)
    }

    fn on_timer(&mut self, now: Instant) {
        self.fire_faults(now);
        if let Some((until, before)) = self.status_until
            && now >= until
        {
            self.dev.status = before;
            self.status_until = None;
        }
        if let Some(Some(s)) = self.stalled_until
            && now >= s
        {
            self.stalled_until = None;
        }
        if let Some((t, every, bytes)) = self.garbage
            && now >= t
        {
            let junk: Vec<u8> = (0..bytes).map(|_| self.fault_rng.random::<u8>()).collect();
            if self.powered() {
                self.port.send(&junk, t);
            }
            self.garbage = every.map(|e| (t + e, Some(e), bytes));
        }
        if let Some(off) = self.power_off_until {
            if now >= off {
                self.power_up(now);
            }
            return;
        }
        if let Some(r) = self.ready_at {
            if now >= r {
                self.ready_at = None;
                let t = self.dev.power_on_telegram();
                self.emit_telegram(None, &t, r);
            }
            return;
        }
        let idle = self.port.tx_idle_at() <= now;
        if idle && self.reset_pending {
            self.reset_pending = false;
            self.power_up(now);
            return;
        }
        if idle && let Some(b) = self.pending_baud.take() {
            self.dev.baud = b;
            self.port.set_baud(b.bits_per_second());
        }
        if self.delayed.as_ref().is_some_and(|(t, _)| now >= *t)
            && let Some((t, reply)) = self.delayed.take()
        {
            self.emit_telegram(None, &reply, t);
        }
        while self.turn_end(self.next_turn) <= now {
            let n = self.next_turn;
            self.next_turn += 1;
            let end = self.turn_end(n);
            // Served in real time on a machine too busy to keep up, the device gives up turns it
            // is far behind on instead of falling further behind (their scans are skipped).
            let late = now.saturating_duration_since(end) > LATE_TURN;
            self.on_turn_end(n, end, late);
        }
    }

    fn fire_faults(&mut self, now: Instant) {
        let mut due = Vec::new();
        for (f, fired) in &mut self.faults {
            let hit = match f.when {
                Trigger::At(d) => now >= self.start + d,
                Trigger::AfterScans(n) => self.telegrams_sent >= n,
            };
            if hit && !*fired {
                *fired = true;
                due.push(f.kind);
            }
        }
        for kind in due {
            match kind {
                FaultKind::Garbage { bytes, every } => self.garbage = Some((now, every, bytes)),
                FaultKind::CorruptCrc { fraction } => self.corrupt_fraction = fraction,
                FaultKind::DropBytes { fraction } => self.drop_fraction = fraction,
                FaultKind::Stall { duration } => {
                    self.port.abort_tx(now);
                    self.stalled_until = Some(duration.map(|d| now + d));
                }
                FaultKind::PowerCycle { off } => self.power_down(off, now),
                FaultKind::StuckBaud { baud } => {
                    self.stuck_baud = Some(baud);
                    self.dev.baud_stuck = true;
                    if let Some(b) = BaudRate::from_bits_per_second(baud) {
                        self.dev.baud = b;
                    }
                    self.pending_baud = None;
                    self.port.set_baud(baud);
                }
                FaultKind::Status { byte, duration } => {
                    let before = self.status_until.map_or(self.dev.status, |(_, b)| b);
                    self.status_until = duration.map(|d| (now + d, before));
                    self.dev.status = StatusByte(byte);
                }
            }
        }
    }

    /// Sends bytes through the fault filters.
    fn emit(&mut self, mut bytes: Vec<u8>, is_frame: bool, at: Instant) {
        if is_frame
            && self.corrupt_fraction > 0.0
            && self.fault_rng.random_bool(self.corrupt_fraction)
            && let Some(last) = bytes.last_mut()
        {
            *last ^= 1 << self.fault_rng.random_range(0..8);
        }
        if self.drop_fraction > 0.0 {
            let p = self.drop_fraction;
            bytes.retain(|_| !self.fault_rng.random_bool(p));
        }
        self.port.send(&bytes, at);
    }

    /// Sends a reply telegram, preceded by an ACK when `ack` says so.
    fn emit_telegram(&mut self, ack: Option<u8>, t: &ReplyTelegram, at: Instant) {
        let Ok(frame) = t.to_bytes() else {
            return;
        };
        if let Some(a) = ack {
            self.emit(vec![a], false, at);
        }
        self.emit(frame, true, at);
    }

    fn on_rx(&mut self, chunk: &RxChunk) {
        // The device reacts the moment the request's last byte is in.
        let now = chunk.at;
        if !self.powered() || self.ready_at.is_some() || self.stalled(now) {
            return;
        }
        let span = byte_time(self.dev.baud.bits_per_second()) * (chunk.bytes.len() as u32 - 1);
        let first_byte_at = chunk.at.checked_sub(span).unwrap_or(chunk.at);
        if first_byte_at.saturating_duration_since(self.last_rx) > MAX_REQUEST_GAP {
            // A telegram with a longer gap inside is dropped silently.
            self.deframer = Deframer::new();
        }
        self.last_rx = chunk.at;
        self.deframer.push(&chunk.bytes);
        let mut requests = Vec::new();
        let own = self.dev.address;
        let addressed = |a: u8| a & 0x80 == 0 && (a == own || a == 0);
        while let Some(ev) = self.deframer.next_event() {
            match ev {
                Event::Frame { frame, .. } if addressed(frame.address()) => {
                    requests.push(Some((frame.code(), DeviceRequest::from_frame(&frame))));
                }
                Event::BadCrc { bytes, .. } if addressed(bytes[1]) => requests.push(None),
                _ => {}
            }
        }
        // The answer leaves after the unit's acknowledgement latency; the cut is immediate.
        let answer_at = now + self.cfg.ack_delay;
        for r in requests {
            // "Requests issued by the host interrupt all transmission procedures" (TL §4.3).
            self.port.abort_tx(now);
            match r {
                None => self.emit(vec![NAK], false, answer_at),
                Some((code, Err(_))) => {
                    self.truth.note_request(code, self.dev.eeprom_writes);
                    let t = self.dev.telegram(Reply::InvalidRequest);
                    self.emit_telegram(Some(ACK), &t, answer_at);
                }
                Some((code, Ok(req))) => {
                    let actions = self.dev.handle(req);
                    self.truth.note_request(code, self.dev.eeprom_writes);
                    self.apply(actions, answer_at);
                }
            }
        }
    }

    fn apply(&mut self, actions: Vec<Action>, now: Instant) {
        for a in actions {
            match a {
                Action::Reply(t) => self.emit_telegram(Some(ACK), &t, now),
                Action::ReplyAfterEepromWrite(t) => {
                    self.emit(vec![ACK], false, now);
                    self.delayed = Some((now + self.cfg.eeprom_write_time, t));
                }
                Action::SwitchBaud(b) => self.pending_baud = Some(b),
                Action::ModeChanged(m) => {
                    if m.is_streaming() {
                        self.stream_from = self.port.tx_idle_at();
                        self.line_free_at_scan_start = true;
                    }
                    self.turns.clear();
                }
                Action::SendOneScan(v) => {
                    self.emit(vec![ACK], false, now);
                    self.one_shot = Some(v);
                    self.turns.clear();
                }
                Action::Reset => {
                    let t = self.dev.telegram(Reply::ResetAck);
                    self.emit_telegram(Some(ACK), &t, now);
                    self.reset_pending = true;
                }
            }
        }
    }

    /// The output the device is producing now, if any.
    fn output(&self) -> Option<Output> {
        match (self.dev.mode, self.one_shot) {
            (Mode::Continuous, _) | (_, Some(ValuesRequest::All)) => Some(Output::Complete),
            (Mode::ContinuousPartial, _) | (_, Some(ValuesRequest::Partial)) => {
                Some(Output::Partial)
            }
            _ => None,
        }
    }

    /// Interlaced rasters the resolution in force cycles through.
    fn rasters(&self) -> &'static [u8] {
        match self.dev.variant.resolution.centidegrees() {
            25 => &[0, 1, 2, 3],
            50 => &[0, 2],
            _ => &[0],
        }
    }

    fn on_turn_end(&mut self, n: u64, end: Instant, late: bool) {
        let output = self.output();
        let variant_field = ScanField::variant(
            self.dev.variant.angle.degrees(),
            self.dev.variant.resolution.centidegrees(),
        );
        // Scan boundaries follow the mirror, whether or not anything is output.
        let (field, partial, k) = match output {
            Some(Output::Partial) => {
                let r = self.rasters();
                let raster = r[(n % r.len() as u64) as usize];
                (ScanField::interlaced(raster), Some(raster), 1)
            }
            _ => {
                let k = variant_field.map_or(1, |f| u64::from(f.turns()));
                (variant_field, None, k)
            }
        };
        let Some(field) = field else {
            return;
        };
        let slot = (n % k) as u16;
        let scan_start = self.turn_end(n - u64::from(slot)) - MIRROR_PERIOD;
        // Only scans that can be sent are measured: at low rates most are skipped (and casting
        // rays for them would only slow a real-time simulation down).
        let sendable = self.one_shot.is_some()
            || (self.line_free_at_scan_start && scan_start >= self.stream_from);
        if output.is_some() && sendable && !late && !self.stalled(end) {
            let pitch = self.pitch.pitch_at(end);
            let cfg = self.dev.config;
            let measurer = Measurer {
                scene: &self.scene,
                calibration: &self.cfg.calibration,
                optics: &self.cfg.optics,
                mode: self.dev.value_coding(),
                units: cfg.units,
                range_m: sensing_range_m(cfg.sensitivity),
            };
            let values = (0..field.count)
                .filter(|&i| field.turn_of(i) == slot)
                .map(|i| {
                    let (raw, truth) = measurer.measure(&field, i, pitch, &mut self.noise_rng);
                    (i, raw, truth)
                })
                .collect();
            self.turns.push_back(Turn {
                n,
                end,
                pitch,
                values,
            });
            while self.turns.len() as u64 > k {
                self.turns.pop_front();
            }
        }
        if u64::from(slot) != k - 1 {
            return;
        }
        // The scan is complete.
        self.scans_completed += 1;
        let line_free = self.port.tx_idle_at() <= end;
        let free_at_start = std::mem::replace(&mut self.line_free_at_scan_start, line_free);
        if output.is_none() {
            return;
        }
        let complete =
            self.turns.len() as u64 == k && self.turns.front().is_some_and(|t| t.n + k - 1 == n);
        if !complete || self.stalled(end) {
            return;
        }
        let first_turn_start = self.turn_end(n + 1 - k) - MIRROR_PERIOD;
        let send = if self.one_shot.is_some() {
            true
        } else {
            free_at_start && line_free && first_turn_start >= self.stream_from
        };
        if !send {
            return;
        }
        self.one_shot = None;
        self.send_scan(field, partial, end);
    }

    fn send_scan(&mut self, field: ScanField, partial: Option<u8>, end: Instant) {
        let mut values = vec![0u16; usize::from(field.count)];
        let mut beams = vec![
            BeamTruth {
                object: None,
                distance_m: None,
                mixed: false,
            };
            usize::from(field.count)
        ];
        for t in &self.turns {
            for &(i, raw, truth) in &t.values {
                values[usize::from(i)] = raw;
                beams[usize::from(i)] = truth;
            }
        }
        let cfg = self.dev.config;
        let real_time = cfg
            .availability
            .real_time_indices()
            .then_some(RealTimeIndices {
                scan: self.scans_completed as u8,
                telegram: self.telegrams_sent as u8,
            });
        let mv = MeasuredValues {
            info: ScanInfo::new(cfg.units, partial.map(PartialScan::from_number)),
            values: values.clone(),
            real_time,
        };
        let t = self.dev.telegram(Reply::MeasuredValues(mv));
        self.emit_telegram(None, &t, end);
        self.truth.push(ScanTruth {
            telegram: self.telegrams_sent,
            scan: self.scans_completed - 1,
            completed_s: self.truth.seconds(end),
            field,
            partial,
            units: cfg.units.code(),
            measuring_mode: self.dev.value_coding().code(),
            turns: self
                .turns
                .iter()
                .map(|t| TurnTruth {
                    end_s: self.truth.seconds(t.end),
                    pitch_rad: t.pitch,
                })
                .collect(),
            values,
            beams,
        });
        self.telegrams_sent += 1;
        self.fire_faults(end);
    }
}
