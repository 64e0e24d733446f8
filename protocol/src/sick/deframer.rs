//! Streaming, sans-IO deframer: bytes in, in any split; frames, ACK/NAK bytes and garbage out.

use super::crc16;
use super::frame::{
    ACK, FRAME_OVERHEAD, Frame, MAX_FRAME_LEN, MAX_FRAME_LEN_WITH_INDICES, NAK, STX,
};

/// One thing found in the byte stream; `offset` is the position of its first byte in the stream.
///
/// Events come out in stream order. A [`Event::BadCrc`] candidate is not consumed: the bytes
/// after its STX are scanned again, so later events may start inside it (this is how a reply
/// that cut a frame short is recovered). Every other event covers bytes no other event covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event<'a> {
    /// A complete frame whose CRC holds.
    Frame {
        /// Stream offset of the STX.
        offset: u64,
        /// The frame.
        frame: Frame<'a>,
    },
    /// A frame candidate (STX, plausible length, all bytes present) whose CRC does not hold.
    BadCrc {
        /// Stream offset of the STX.
        offset: u64,
        /// The candidate's bytes, STX through the (wrong) CRC.
        bytes: &'a [u8],
        /// The CRC computed over the candidate.
        computed: u16,
    },
    /// A lone ACK byte (0x06) outside any frame candidate.
    Ack {
        /// Stream offset of the byte.
        offset: u64,
    },
    /// A lone NAK byte (0x15) outside any frame candidate.
    ///
    /// The bytes of a candidate given up ([`Event::BadCrc`], or an incomplete one at
    /// [`Deframer::finish`]) are scanned again, so a 0x15 data byte of a frame a request cut
    /// short (a value of 277 cm is 0115h) is reported as a NAK as well. Whether it answers a
    /// request is for the caller to decide, from when the request was sent.
    Nak {
        /// Stream offset of the byte.
        offset: u64,
    },
    /// A run of bytes that belong to no frame and are neither ACK nor NAK.
    Garbage {
        /// Stream offset of the run's first byte.
        offset: u64,
        /// Length of the run.
        len: u64,
    },
}

impl Event<'_> {
    /// Stream offset of the event's first byte.
    #[must_use]
    pub fn offset(&self) -> u64 {
        match *self {
            Event::Frame { offset, .. }
            | Event::BadCrc { offset, .. }
            | Event::Ack { offset }
            | Event::Nak { offset }
            | Event::Garbage { offset, .. } => offset,
        }
    }

    /// Number of stream bytes the event spans.
    #[must_use]
    pub fn len(&self) -> u64 {
        match *self {
            Event::Frame { frame, .. } => frame.as_bytes().len() as u64,
            Event::BadCrc { bytes, .. } => bytes.len() as u64,
            Event::Ack { .. } | Event::Nak { .. } => 1,
            Event::Garbage { len, .. } => len,
        }
    }

    /// Always false: every event spans at least one byte (present for API symmetry with `len`).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Short lower-case name of the event kind: "frame", "bad_crc", "ack", "nak" or "garbage".
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Event::Frame { .. } => "frame",
            Event::BadCrc { .. } => "bad_crc",
            Event::Ack { .. } => "ack",
            Event::Nak { .. } => "nak",
            Event::Garbage { .. } => "garbage",
        }
    }
}

/// What the bytes at the scan position amount to.
enum Candidate {
    /// Not enough bytes yet to decide; the candidate needs this many bytes in all.
    NeedMore(usize),
    /// STX followed by an impossible length: the STX is garbage.
    Invalid,
    /// All bytes present; CRC computed.
    Complete { total: usize, computed: u16 },
}

/// Splits a byte stream into LMS2xx telegrams, ACK/NAK bytes and garbage.
///
/// Push bytes with [`push`](Self::push) in any split, then drain [`next_event`](Self::next_event)
/// until it returns `None`; at the end of the stream call [`finish`](Self::finish) and drain
/// again. The events do not depend on how the input was split.
///
/// Rules: a frame candidate starts at STX (0x02); its length field is bounded before any byte is
/// buffered (1 ..= limit − 6, the limit being [`MAX_FRAME_LEN`] or, with real-time indices,
/// [`MAX_FRAME_LEN_WITH_INDICES`]); a candidate with an impossible length makes its STX garbage;
/// a complete candidate with a wrong CRC is reported and the scan resumes at the byte after its
/// STX. 0x06 and 0x15 are ACK/NAK only outside a candidate. Buffered memory is bounded by the
/// frame limit plus whatever was pushed and not yet drained.
///
/// A noise STX with a plausible length holds back the bytes after it until the candidate is
/// complete. On a live line, call [`finish`](Self::finish) once the line has been idle longer
/// than the LMS's 14 ms inter-byte limit (TL §4.3): the stalled candidate is given up and an
/// ACK and reply hidden behind it come out at once; later pushes continue the same stream.
#[derive(Debug, Clone)]
pub struct Deframer {
    buf: Vec<u8>,
    /// Stream offset of `buf[0]`.
    base: u64,
    /// First byte of `buf` not yet accounted for by an event (or the pending garbage run).
    pos: usize,
    garbage_start: u64,
    garbage_len: u64,
    /// The candidate at this stream offset already had its CRC computed (value kept so that a
    /// garbage event emitted before it does not cost a second CRC pass).
    checked: Option<(u64, u16)>,
    /// `buf.len()` the pending candidate needs before it can be decided; lets a byte-by-byte
    /// feeder skip re-examining the candidate on every byte.
    wait_len: usize,
    max_frame_len: usize,
    eof: bool,
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new()
    }
}

impl Deframer {
    /// A deframer for standard telegrams (at most [`MAX_FRAME_LEN`] bytes).
    #[must_use]
    pub fn new() -> Self {
        Self::with_max_frame_len(MAX_FRAME_LEN)
    }

    /// A deframer that also accepts B0 frames carrying real-time indices
    /// (at most [`MAX_FRAME_LEN_WITH_INDICES`] bytes).
    #[must_use]
    pub fn with_real_time_indices() -> Self {
        Self::with_max_frame_len(MAX_FRAME_LEN_WITH_INDICES)
    }

    fn with_max_frame_len(max_frame_len: usize) -> Self {
        Self {
            buf: Vec::with_capacity(4096),
            base: 0,
            pos: 0,
            garbage_start: 0,
            garbage_len: 0,
            checked: None,
            wait_len: 0,
            max_frame_len,
            eof: false,
        }
    }

    /// The largest frame this deframer accepts, in bytes.
    #[must_use]
    pub fn max_frame_len(&self) -> usize {
        self.max_frame_len
    }

    /// Total number of bytes pushed so far (the stream offset of the next pushed byte).
    #[must_use]
    pub fn stream_len(&self) -> u64 {
        self.base + self.buf.len() as u64
    }

    /// Appends bytes to the stream. Clears a previous [`finish`](Self::finish): offsets go on
    /// counting from where the stream left off.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 {
            self.buf.drain(..self.pos);
            self.base += self.pos as u64;
            self.wait_len = self.wait_len.saturating_sub(self.pos);
            self.pos = 0;
        }
        if let [b] = bytes {
            self.buf.push(*b);
        } else {
            self.buf.extend_from_slice(bytes);
        }
        self.eof = false;
    }

    /// Marks the end of the stream: an incomplete candidate left at the end is given up (its STX
    /// becomes garbage and the bytes after it are scanned), and the last garbage run is reported.
    pub fn finish(&mut self) {
        self.eof = true;
        self.wait_len = 0;
    }

    /// The next event, or `None` when more bytes are needed (or, after `finish`, when done).
    pub fn next_event(&mut self) -> Option<Event<'_>> {
        if !self.eof && self.buf.len() < self.wait_len {
            return None;
        }
        loop {
            if self.pos == self.buf.len() {
                if self.eof {
                    return self.take_garbage();
                }
                return None;
            }
            match self.buf[self.pos] {
                STX => match self.examine() {
                    Candidate::NeedMore(need) if !self.eof => {
                        self.wait_len = self.pos + need;
                        return None;
                    }
                    Candidate::NeedMore(_) | Candidate::Invalid => self.add_garbage(1),
                    Candidate::Complete { total, computed } => {
                        let offset = self.base + self.pos as u64;
                        if self.garbage_len > 0 {
                            self.checked = Some((offset, computed));
                            return self.take_garbage();
                        }
                        let start = self.pos;
                        let bytes = &self.buf[start..start + total];
                        let received = u16::from_le_bytes([bytes[total - 2], bytes[total - 1]]);
                        if computed == received {
                            self.pos += total;
                            let frame = Frame::from_checked(&self.buf[start..start + total]);
                            return Some(Event::Frame { offset, frame });
                        }
                        self.pos += 1;
                        let bytes = &self.buf[start..start + total];
                        return Some(Event::BadCrc {
                            offset,
                            bytes,
                            computed,
                        });
                    }
                },
                b @ (ACK | NAK) => {
                    if self.garbage_len > 0 {
                        return self.take_garbage();
                    }
                    let offset = self.base + self.pos as u64;
                    self.pos += 1;
                    return Some(if b == ACK {
                        Event::Ack { offset }
                    } else {
                        Event::Nak { offset }
                    });
                }
                _ => {
                    let rest = &self.buf[self.pos..];
                    let n = rest
                        .iter()
                        .position(|&c| c == STX || c == ACK || c == NAK)
                        .unwrap_or(rest.len());
                    self.add_garbage(n);
                }
            }
        }
    }

    fn examine(&self) -> Candidate {
        let rest = &self.buf[self.pos..];
        if rest.len() < 4 {
            return Candidate::NeedMore(4);
        }
        let length = usize::from(u16::from_le_bytes([rest[2], rest[3]]));
        if length == 0 || length + FRAME_OVERHEAD > self.max_frame_len {
            return Candidate::Invalid;
        }
        let total = length + FRAME_OVERHEAD;
        if rest.len() < total {
            return Candidate::NeedMore(total);
        }
        let offset = self.base + self.pos as u64;
        let computed = match self.checked {
            Some((o, crc)) if o == offset => crc,
            _ => crc16(&rest[..total - 2]),
        };
        Candidate::Complete { total, computed }
    }

    fn add_garbage(&mut self, n: usize) {
        if self.garbage_len == 0 {
            self.garbage_start = self.base + self.pos as u64;
        }
        self.garbage_len += n as u64;
        self.pos += n;
    }

    fn take_garbage(&mut self) -> Option<Event<'static>> {
        if self.garbage_len == 0 {
            return None;
        }
        let event = Event::Garbage {
            offset: self.garbage_start,
            len: self.garbage_len,
        };
        self.garbage_len = 0;
        Some(event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinds(bytes: &[u8]) -> Vec<(&'static str, u64, u64)> {
        let mut d = Deframer::new();
        d.push(bytes);
        d.finish();
        let mut out = Vec::new();
        while let Some(e) = d.next_event() {
            out.push((e.kind(), e.offset(), e.len()));
        }
        out
    }

    const A0: [u8; 9] = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];

    #[test]
    fn ack_then_frame_then_garbage() {
        let mut s = vec![0x06];
        s.extend_from_slice(&A0);
        s.extend_from_slice(&[0xAA, 0xBB, 0x15]);
        assert_eq!(
            kinds(&s),
            [
                ("ack", 0, 1),
                ("frame", 1, 9),
                ("garbage", 10, 2),
                ("nak", 12, 1)
            ]
        );
    }

    #[test]
    fn ack_inside_a_frame_is_data() {
        // An A0 reply with data byte 06 and status 15: both belong to the frame.
        let mut f = vec![0x02, 0x80, 0x03, 0x00, 0xA0, 0x06, 0x15];
        let crc = crc16(&f);
        f.extend_from_slice(&crc.to_le_bytes());
        assert_eq!(kinds(&f), [("frame", 0, 9)]);
    }

    #[test]
    fn cut_off_frame_is_rescanned() {
        // A 732-byte B0 announced, cut after 3 bytes of data by ACK + A0 reply.
        let mut s = vec![0x02, 0x80, 0xD6, 0x02, 0xB0, 0x69, 0x41, 0x06];
        s.extend_from_slice(&A0);
        s.resize(732 + 20, 0x33);
        let k = kinds(&s);
        assert_eq!(k[0], ("bad_crc", 0, 732));
        assert_eq!(k[1], ("garbage", 1, 6));
        assert_eq!(k[2], ("ack", 7, 1));
        assert_eq!(k[3], ("frame", 8, 9));
        assert_eq!(k[4], ("garbage", 17, 752 - 17));
        assert_eq!(k.len(), 5);
    }

    #[test]
    fn oversized_length_is_rejected_before_buffering() {
        // Length 807 makes an 813-byte frame: too long for the standard limit.
        let s = [0x02, 0x80, 0x27, 0x03, 0xB0];
        let mut d = Deframer::new();
        d.push(&s);
        assert_eq!(d.next_event(), None);
        d.finish();
        assert_eq!(d.next_event().map(|e| e.kind()), Some("garbage"));
        // With real-time indices an 813-byte frame is possible, so the deframer waits.
        let mut d = Deframer::with_real_time_indices();
        d.push(&s);
        assert_eq!(d.next_event(), None);
        assert_eq!(d.buf.len(), 5);
    }

    #[test]
    fn finish_on_idle_releases_a_reply_behind_a_noise_stx() {
        // Noise STX announcing 0x40 bytes, then ACK + A0 reply; the line then goes quiet.
        let mut d = Deframer::new();
        d.push(&[0x02, 0x80, 0x40, 0x00, 0x06]);
        d.push(&A0);
        assert_eq!(d.next_event(), None);
        d.finish();
        let mut got = Vec::new();
        while let Some(e) = d.next_event() {
            got.push((e.kind(), e.offset()));
        }
        assert_eq!(got, [("garbage", 0), ("ack", 4), ("frame", 5)]);
        // The stream goes on after the idle flush, offsets continuing.
        d.push(&[0x15]);
        assert_eq!(d.next_event(), Some(Event::Nak { offset: 14 }));
    }

    #[test]
    fn incomplete_candidate_at_end_is_given_up() {
        let mut s = vec![0x02, 0x80, 0x10, 0x00];
        s.extend_from_slice(&A0);
        assert_eq!(kinds(&s), [("garbage", 0, 4), ("frame", 4, 9)]);
    }
}
