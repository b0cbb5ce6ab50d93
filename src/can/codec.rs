//! The DBC signal codec: compiled once from can-dbc's AST, run on every frame.
//!
//! Loading a DBC is slow and allocates; decoding a frame must do neither.
//! So [`Database::load`] parses the files with can-dbc and compiles every
//! message into a [`MessagePlan`] and every signal into a [`SignalPlan`]
//! that holds what the hot path needs already worked out: the bit walk
//! (Intel or Motorola), the sign, the scaling, the valid raw range that the
//! DBC's `[min|max]` implies, and the value table. [`SignalPlan::decode`],
//! [`SignalPlan::encode`] and their relatives take slices, never allocate
//! and never panic on a short slice.
//!
//! Conventions, chosen to agree with cantools (tests/codec_oracle.rs checks
//! them against it):
//! - physical = raw · factor + offset, with the raw value sign-extended for
//!   signed signals (or reinterpreted as IEEE float for `SIG_VALTYPE_`).
//! - encoding rounds (physical − offset) / factor to the nearest raw value,
//!   ties to even (Python's `round`).
//! - Motorola start bits use the DBC "sawtooth" numbering: the start bit is
//!   the signal's most significant bit, bit 7 of byte 0 is bit 7, bit 0 of
//!   byte 1 is bit 8.
//!
//! J1939 (SAE J1939-71) reserves the top of an unsigned parameter's raw range:
//! for 8 bits or more, a raw value whose most significant byte is 0xFF means
//! "not available" and 0xFE "error" (0xFF/0xFE for one byte, 0xFFxx/0xFExx
//! for two, 0xFFxxxxxx/0xFExxxxxx for four); for 2 to 7 bits, all ones means
//! "not available" and all ones − 1 "error". A DBC written for J1939 puts
//! its `[min|max]` below those values, so [`SignalPlan::decode_checked`]
//! reports a raw value above the DBC range as [`DecodeFault::NotAvailable`]
//! or [`DecodeFault::Error`] when it matches those patterns, and as
//! [`DecodeFault::OutOfRange`] otherwise. A counter declared `[0|15]` keeps
//! 15 as a valid value. A range of `[0|0]` (or one that holds no raw value)
//! means "no range": every raw value is then valid.

use std::borrow::Cow;
use std::fmt;
use std::path::{Path, PathBuf};

/// The largest CAN FD payload, in bytes.
pub const MAX_PAYLOAD: usize = 64;

/// Vector's pseudo-message that holds signals not assigned to any frame.
const INDEPENDENT_SIGNALS_MESSAGE: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// Why a DBC, or a part of it, cannot be compiled. Every variant displays as
/// one line; the outer variants name the file.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error("{}: cannot read the DBC file: {err}", path.display())]
    Read { path: PathBuf, err: std::io::Error },
    #[error("{origin}: not a DBC text file (neither UTF-8 nor Windows-1252)")]
    Encoding { origin: String },
    #[error("{origin}:{line}:{column}: DBC syntax error, {expected}: `{text}`")]
    Syntax { origin: String, line: usize, column: usize, expected: String, text: String },
    #[error("{origin}: DBC error: {detail}")]
    Dbc { origin: String, detail: String },
    #[error("signal {signal}: {problem}")]
    Signal { signal: String, problem: PlanError },
    #[error("message {message}: {problem}")]
    Message { message: String, problem: PlanError },
    /// A signal's error, in the message that holds it.
    #[error("message {message}: {inner}")]
    InMessage { message: String, inner: Box<CodecError> },
    /// Any error above, in the file that holds it.
    #[error("{origin}: {inner}")]
    InFile { origin: String, inner: Box<CodecError> },
    #[error("{origin}: message {name} (ID 0x{id:X}) is also defined, differently, in {first_origin}")]
    DuplicateId { origin: String, first_origin: String, name: String, id: u32 },
    #[error(
        "{origin}: message name {name} (ID 0x{id:X}) is already used for ID 0x{first_id:X} in {first_origin}"
    )]
    DuplicateName { origin: String, first_origin: String, name: String, id: u32, first_id: u32 },
}

/// What is wrong with one signal or message definition.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("length {0} bits is outside 1..=64")]
    Length(u64),
    #[error("start bit {0} lies beyond a 64-byte frame")]
    StartBit(u64),
    #[error("bits {first}..={last} (start bit {start_bit}) do not fit in a {size}-byte frame")]
    DoesNotFit { start_bit: u64, first: usize, last: usize, size: usize },
    #[error("factor {0} is not a finite, non-zero number")]
    Factor(f64),
    #[error("offset {0} is not a finite number")]
    Offset(f64),
    #[error("a {kind} signal must be {bits} bits long, not {length}")]
    FloatLength { kind: &'static str, bits: u8, length: u8 },
    #[error("shares bits with signal {0}")]
    Overlap(String),
    #[error("signal name is used twice")]
    DuplicateSignal,
    #[error("length {0} bytes is more than 64")]
    Size(u64),
    #[error("standard ID 0x{0:X} does not fit in 11 bits (a 29-bit ID is written with bit 31 set)")]
    StandardId(u64),
    #[error("BO_ ID 0x{0:X} has bits 29 or 30 set: no 29-bit ID")]
    ExtendedId(u64),
    #[error("is multiplexed (m{0}) but the message has no single multiplexor (M) to select it")]
    NoMultiplexor(u64),
    #[error("SG_MUL_VAL_ names {0}, which is not an integer signal of the message")]
    UnknownMultiplexor(String),
    #[error("its multiplexors form a loop or a chain deeper than {MAX_MUX_DEPTH} levels")]
    MuxDepth,
}

/// The deepest chain of multiplexors a signal may sit behind.
const MAX_MUX_DEPTH: usize = 8;

/// Why a decoded value must not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeFault {
    #[error("not available (J1939)")]
    NotAvailable,
    #[error("error indicator (J1939)")]
    Error,
    #[error("outside the DBC range")]
    OutOfRange,
    #[error("frame too short for the signal")]
    Truncated,
}

/// Bit order of a signal in the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ByteOrder {
    /// Little-endian, `@1`: the start bit is the least significant bit.
    Intel,
    /// Big-endian, `@0`: the start bit is the most significant bit, in the
    /// sawtooth numbering.
    Motorola,
}

/// How the raw bits are read as a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ValueKind {
    Unsigned,
    Signed,
    /// `SIG_VALTYPE_ ... : 1`, 32 bits.
    Float32,
    /// `SIG_VALTYPE_ ... : 2`, 64 bits.
    Float64,
}

/// The signal's part in multiplexing (`M`, `mN`, `mNM`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Multiplex {
    Plain,
    /// The switch itself.
    Multiplexor,
    /// Present when the switch holds this value.
    MultiplexedBy(u64),
    /// Present when the (outer) switch holds this value, and a switch itself.
    MultiplexorMultiplexedBy(u64),
}

/// One signal, compiled: everything the hot path needs is precomputed.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalPlan {
    /// The signal's name: its `SystemSignalLongSymbol` when the DBC gives
    /// one (Vector's DBCs cut SG_ names to 32 characters and keep the full
    /// name there, as CANdb++ and cantools show it), else the SG_ name.
    name: String,
    /// The name on the SG_ line, which SG_MUL_VAL_ and VAL_ lines use.
    dbc_name: String,
    unit: String,
    comment: Option<String>,
    start_bit: u16,
    /// Intel: the LSB's bit number. Motorola: the MSB's position counted from
    /// bit 7 of byte 0, most significant first.
    first_bit: u16,
    length: u8,
    byte_order: ByteOrder,
    kind: ValueKind,
    multiplex: Multiplex,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
    /// Whether the DBC's `[min|max]` is a real range (not `[0|0]`).
    has_range: bool,
    /// All ones in `length` bits.
    mask: u64,
    /// Valid raw values (sign-extended for signed signals), inclusive; the
    /// representable range when the DBC gives none.
    raw_lo: i128,
    raw_hi: i128,
    /// The smallest payload that holds the whole signal.
    bytes_needed: usize,
    /// The factor and offset as integers, when they are (|x| ≤ 2^53).
    int_factor: Option<i128>,
    int_offset: Option<i128>,
    /// Value table as (raw pattern, description), sorted by raw pattern.
    choices: Vec<(u64, String)>,
    /// When the signal is present: every level must select it (empty for
    /// a plain signal). Filled in by [`MessagePlan::compile`].
    mux: Vec<MuxLevel>,
}

/// One level of a multiplexing condition: the multiplexor's raw value must
/// lie in one of `ranges` (inclusive). Simple multiplexing (`mN`) is one
/// level with the range N..=N; extended multiplexing (`SG_MUL_VAL_`) may
/// give several ranges, and a multiplexor that is itself multiplexed
/// (`mNM`) adds its own levels, so a condition is the whole chain.
#[derive(Debug, Clone, PartialEq)]
pub struct MuxLevel {
    /// The multiplexor signal, without a condition of its own.
    pub multiplexor: SignalPlan,
    pub ranges: Vec<(u64, u64)>,
}

impl MuxLevel {
    fn selects(&self, data: &[u8]) -> bool {
        let raw = self.multiplexor.extract_raw(data);
        self.ranges.iter().any(|&(lo, hi)| (lo..=hi).contains(&raw))
    }
}

impl fmt::Display for MuxLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} in ", self.multiplexor.name())?;
        for (i, (lo, hi)) in self.ranges.iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            if lo == hi { write!(f, "{sep}{lo}")? } else { write!(f, "{sep}{lo}..={hi}")? }
        }
        Ok(())
    }
}

impl SignalPlan {
    /// Compiles a signal read as an integer. [`MessagePlan::compile`] also
    /// attaches the value table, comment and `SIG_VALTYPE_` from the DBC.
    pub fn compile(sig: &can_dbc::Signal) -> Result<SignalPlan, CodecError> {
        let fail = |problem| CodecError::Signal { signal: sig.name.clone(), problem };
        let length = match u8::try_from(sig.size) {
            Ok(n @ 1..=64) => n,
            _ => return Err(fail(PlanError::Length(sig.size))),
        };
        let start_bit = match u16::try_from(sig.start_bit) {
            Ok(b) if usize::from(b) < MAX_PAYLOAD * 8 => b,
            _ => return Err(fail(PlanError::StartBit(sig.start_bit))),
        };
        if !sig.factor.is_finite() || sig.factor == 0.0 {
            return Err(fail(PlanError::Factor(sig.factor)));
        }
        if !sig.offset.is_finite() {
            return Err(fail(PlanError::Offset(sig.offset)));
        }
        let (byte_order, first_bit) = match sig.byte_order {
            can_dbc::ByteOrder::LittleEndian => (ByteOrder::Intel, start_bit),
            can_dbc::ByteOrder::BigEndian => (ByteOrder::Motorola, 8 * (start_bit / 8) + (7 - start_bit % 8)),
        };
        // Intel bits run upwards from the LSB, Motorola positions run on from
        // the MSB, so either way the last position is first + length − 1.
        let last = usize::from(first_bit) + usize::from(length) - 1;
        let bytes_needed = last / 8 + 1;
        if bytes_needed > MAX_PAYLOAD {
            return Err(fail(PlanError::DoesNotFit {
                start_bit: sig.start_bit,
                first: usize::from(first_bit),
                last,
                size: MAX_PAYLOAD,
            }));
        }
        let kind = match sig.value_type {
            can_dbc::ValueType::Signed => ValueKind::Signed,
            can_dbc::ValueType::Unsigned => ValueKind::Unsigned,
        };
        let multiplex = match sig.multiplexer_indicator {
            can_dbc::MultiplexIndicator::Plain => Multiplex::Plain,
            can_dbc::MultiplexIndicator::Multiplexor => Multiplex::Multiplexor,
            can_dbc::MultiplexIndicator::MultiplexedSignal(v) => Multiplex::MultiplexedBy(v),
            can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => {
                Multiplex::MultiplexorMultiplexedBy(v)
            }
        };
        let mut plan = SignalPlan {
            name: sig.name.clone(),
            dbc_name: sig.name.clone(),
            unit: sig.unit.clone(),
            comment: None,
            start_bit,
            first_bit,
            length,
            byte_order,
            kind,
            multiplex,
            factor: sig.factor,
            offset: sig.offset,
            min: numeric(&sig.min),
            max: numeric(&sig.max),
            has_range: false,
            mask: low_mask(u32::from(length)),
            raw_lo: 0,
            raw_hi: 0,
            bytes_needed,
            int_factor: exact_integer(sig.factor),
            int_offset: exact_integer(sig.offset),
            choices: Vec::new(),
            mux: Vec::new(),
        };
        plan.compute_raw_range();
        Ok(plan)
    }

    /// Works out `raw_lo..=raw_hi` from the kind, length and DBC range.
    fn compute_raw_range(&mut self) {
        let (rep_lo, rep_hi) = self.representable();
        self.raw_lo = rep_lo;
        self.raw_hi = rep_hi;
        self.has_range = false;
        if matches!(self.kind, ValueKind::Float32 | ValueKind::Float64) {
            self.has_range = self.min < self.max;
            return;
        }
        if self.min.partial_cmp(&self.max) != Some(std::cmp::Ordering::Less) {
            return; // [0|0], inverted or NaN: no range
        }
        let a = (self.min - self.offset) / self.factor;
        let b = (self.max - self.offset) / self.factor;
        let (q_lo, q_hi) = if a <= b { (a, b) } else { (b, a) };
        // A DBC's decimal bounds rarely land exactly on the raw grid in
        // binary (642.55 / 0.01 = 64255.00000000001): forgive a few ulps
        // before rounding inwards.
        let tol = |q: f64| 1e-6 + 1e-12 * q.abs();
        let lo = float_to_i128((q_lo - tol(q_lo)).ceil()).max(rep_lo);
        let hi = float_to_i128((q_hi + tol(q_hi)).floor()).min(rep_hi);
        if lo <= hi {
            self.raw_lo = lo;
            self.raw_hi = hi;
            self.has_range = true;
        }
    }

    /// The raw values the bits can hold, sign-extended for signed signals.
    fn representable(&self) -> (i128, i128) {
        let n = u32::from(self.length);
        match self.kind {
            ValueKind::Signed => (-(1i128 << (n - 1)), (1i128 << (n - 1)) - 1),
            _ => (0, i128::from(self.mask)),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn unit(&self) -> &str {
        &self.unit
    }
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// The start bit as the DBC writes it.
    pub fn start_bit(&self) -> u16 {
        self.start_bit
    }
    /// Length in bits, 1..=64.
    pub fn length(&self) -> u8 {
        self.length
    }
    pub fn byte_order(&self) -> ByteOrder {
        self.byte_order
    }
    pub fn kind(&self) -> ValueKind {
        self.kind
    }
    pub fn is_signed(&self) -> bool {
        self.kind == ValueKind::Signed
    }
    pub fn multiplex(&self) -> Multiplex {
        self.multiplex
    }
    pub fn factor(&self) -> f64 {
        self.factor
    }
    pub fn offset(&self) -> f64 {
        self.offset
    }
    /// The DBC's minimum, as written.
    pub fn min(&self) -> f64 {
        self.min
    }
    /// The DBC's maximum, as written.
    pub fn max(&self) -> f64 {
        self.max
    }
    /// Whether the DBC gives a range (anything but `[0|0]` or an empty one).
    pub fn has_range(&self) -> bool {
        self.has_range
    }
    /// The valid raw values, inclusive, sign-extended for signed signals.
    pub fn raw_range(&self) -> (i128, i128) {
        (self.raw_lo, self.raw_hi)
    }
    /// The smallest payload, in bytes, that holds the whole signal.
    pub fn bytes_needed(&self) -> usize {
        self.bytes_needed
    }
    /// The value table as (raw value, description), sorted by raw value.
    pub fn choices(&self) -> &[(u64, String)] {
        &self.choices
    }

    /// The multiplexing condition, outermost level last; empty when the
    /// signal is in every frame of its message.
    pub fn mux_condition(&self) -> &[MuxLevel] {
        &self.mux
    }

    /// Whether the frame carries this signal: every multiplexor level
    /// selects it. Always true for a plain signal. No allocation.
    #[inline]
    pub fn is_selected(&self, data: &[u8]) -> bool {
        self.mux.iter().all(|level| level.selects(data))
    }

    /// The condition in words, for `check-config`: `always`, or
    /// `Mux in 2 and Outer in 0..=3`.
    pub fn describe_condition(&self) -> String {
        if self.mux.is_empty() {
            return "in every frame".to_string();
        }
        let levels: Vec<String> = self.mux.iter().map(ToString::to_string).collect();
        format!("when {}", levels.join(" and "))
    }

    /// The byte an 8-bit signal fills exactly, in either byte order.
    pub fn first_byte_if_whole(&self) -> Option<usize> {
        (self.length == 8 && self.first_bit.is_multiple_of(8)).then_some(usize::from(self.first_bit / 8))
    }

    /// The value type in words: unsigned, signed, float32, float64.
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            ValueKind::Unsigned => "unsigned",
            ValueKind::Signed => "signed",
            ValueKind::Float32 => "float32",
            ValueKind::Float64 => "float64",
        }
    }

    /// The raw bits of the signal, right-aligned. Bytes beyond `data` read
    /// as zero.
    pub fn extract_raw(&self, data: &[u8]) -> u64 {
        let len = u32::from(self.length);
        let mut pos = usize::from(self.first_bit);
        let mut raw = 0u64;
        let mut done = 0u32;
        match self.byte_order {
            ByteOrder::Intel => {
                while done < len {
                    let byte = u64::from(data.get(pos / 8).copied().unwrap_or(0));
                    let bit = (pos % 8) as u32;
                    let take = (8 - bit).min(len - done);
                    raw |= ((byte >> bit) & low_mask(take)) << done;
                    done += take;
                    pos += take as usize;
                }
            }
            ByteOrder::Motorola => {
                while done < len {
                    let byte = u64::from(data.get(pos / 8).copied().unwrap_or(0));
                    let avail = 8 - (pos % 8) as u32;
                    let take = avail.min(len - done);
                    // `raw` holds `done` < 64 − take bits here, so nothing is lost.
                    raw = (raw << take) | ((byte >> (avail - take)) & low_mask(take));
                    done += take;
                    pos += take as usize;
                }
            }
        }
        raw
    }

    /// Writes the low `length` bits of `raw` into the signal's bits, leaving
    /// every other bit alone. Bits beyond `data` are not written.
    pub fn encode_raw(&self, raw: u64, data: &mut [u8]) {
        let raw = raw & self.mask;
        let len = u32::from(self.length);
        let mut pos = usize::from(self.first_bit);
        let mut done = 0u32;
        match self.byte_order {
            ByteOrder::Intel => {
                while done < len {
                    let bit = (pos % 8) as u32;
                    let take = (8 - bit).min(len - done);
                    let field = (low_mask(take) << bit) as u8;
                    let bits = (((raw >> done) & low_mask(take)) << bit) as u8;
                    if let Some(b) = data.get_mut(pos / 8) {
                        *b = (*b & !field) | bits;
                    }
                    done += take;
                    pos += take as usize;
                }
            }
            ByteOrder::Motorola => {
                while done < len {
                    let avail = 8 - (pos % 8) as u32;
                    let take = avail.min(len - done);
                    let shift = avail - take;
                    let field = (low_mask(take) << shift) as u8;
                    let bits = (((raw >> (len - done - take)) & low_mask(take)) << shift) as u8;
                    if let Some(b) = data.get_mut(pos / 8) {
                        *b = (*b & !field) | bits;
                    }
                    done += take;
                    pos += take as usize;
                }
            }
        }
    }

    /// The physical value of the signal in `data`, unchecked.
    pub fn decode(&self, data: &[u8]) -> f64 {
        self.raw_to_physical(self.extract_raw(data))
    }

    /// The physical value, or why it must not be used: a frame too short,
    /// a J1939 not-available or error value, or a value outside the DBC range.
    pub fn decode_checked(&self, data: &[u8]) -> Result<f64, DecodeFault> {
        if data.len() < self.bytes_needed {
            return Err(DecodeFault::Truncated);
        }
        let raw = self.extract_raw(data);
        match self.kind {
            ValueKind::Float32 | ValueKind::Float64 => {
                let physical = self.raw_to_physical(raw);
                let outside = self.has_range && !(self.min..=self.max).contains(&physical);
                if !physical.is_finite() || outside {
                    return Err(DecodeFault::OutOfRange);
                }
                Ok(physical)
            }
            ValueKind::Unsigned | ValueKind::Signed => {
                let value = self.raw_as_i128(raw);
                if self.has_range && (value < self.raw_lo || value > self.raw_hi) {
                    return Err(if value > self.raw_hi && self.is_not_available(raw) {
                        DecodeFault::NotAvailable
                    } else if value > self.raw_hi && self.is_error(raw) {
                        DecodeFault::Error
                    } else {
                        DecodeFault::OutOfRange
                    });
                }
                Ok(self.raw_to_physical(raw))
            }
        }
    }

    /// physical = raw · factor + offset, raw read as the signal's kind.
    ///
    /// With an integral factor the product is exact (and so is the sum with
    /// an integral offset) and rounds to f64 once, as cantools computes it
    /// in Python integers; it differs from raw as f64 · factor only above
    /// 2^53.
    pub fn raw_to_physical(&self, raw: u64) -> f64 {
        let value = match self.kind {
            ValueKind::Unsigned | ValueKind::Signed => {
                let raw = self.raw_as_i128(raw);
                if let Some(factor) = self.int_factor {
                    // |raw| ≤ 2^64 and |factor| ≤ 2^53: no overflow.
                    let product = raw * factor;
                    return match self.int_offset {
                        Some(offset) => (product + offset) as f64,
                        None => product as f64 + self.offset,
                    };
                }
                raw as f64
            }
            ValueKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            ValueKind::Float64 => f64::from_bits(raw),
        };
        value * self.factor + self.offset
    }

    /// The raw value that encodes `physical`: rounded to the nearest raw
    /// value (ties to even) and saturated to the valid raw range, which for
    /// a J1939 range lies below the not-available value. NaN encodes as not
    /// available. Float signals are not rounded or saturated.
    pub fn physical_to_raw(&self, physical: f64) -> u64 {
        let scaled = (physical - self.offset) / self.factor;
        match self.kind {
            ValueKind::Float32 => u64::from((scaled as f32).to_bits()),
            ValueKind::Float64 => scaled.to_bits(),
            ValueKind::Unsigned | ValueKind::Signed => {
                if scaled.is_nan() {
                    return self.not_available_raw();
                }
                // `as` saturates, so ±∞ and huge values land on the bounds.
                let value = float_to_i128(scaled.round_ties_even()).clamp(self.raw_lo, self.raw_hi);
                (value as u64) & self.mask
            }
        }
    }

    /// Encodes `physical` (see [`SignalPlan::physical_to_raw`]) into `data`.
    pub fn encode(&self, physical: f64, data: &mut [u8]) {
        self.encode_raw(self.physical_to_raw(physical), data);
    }

    /// Writes the J1939 not-available value (all ones).
    pub fn encode_not_available(&self, data: &mut [u8]) {
        self.encode_raw(self.not_available_raw(), data);
    }

    /// All ones: J1939's "not available" for every length.
    pub fn not_available_raw(&self) -> u64 {
        self.mask
    }

    /// Whether `raw` is a J1939 not-available value: for unsigned signals of
    /// 8 bits or more, the top byte is 0xFF; of 2 to 7 bits, all ones.
    /// Never for 1-bit, signed or float signals.
    pub fn is_not_available(&self, raw: u64) -> bool {
        self.top_indicator(raw) == Some(0xFF)
    }

    /// Whether `raw` is a J1939 error value: for unsigned signals of 8 bits
    /// or more, the top byte is 0xFE; of 2 to 7 bits, all ones − 1.
    pub fn is_error(&self, raw: u64) -> bool {
        self.top_indicator(raw) == Some(0xFE)
    }

    /// The J1939 indicator byte of `raw`: its top 8 bits for long signals,
    /// or the value padded with ones to 8 bits for short ones.
    fn top_indicator(&self, raw: u64) -> Option<u64> {
        let raw = raw & self.mask;
        match (self.kind, self.length) {
            (ValueKind::Unsigned, 8..) => Some(raw >> (self.length - 8)),
            (ValueKind::Unsigned, 2..) => Some(raw | (0xFF & !self.mask)),
            _ => None,
        }
    }

    /// The description the value table gives `raw`, if any.
    pub fn value_name(&self, raw: u64) -> Option<&str> {
        let raw = raw & self.mask;
        self.choices.binary_search_by_key(&raw, |(value, _)| *value).ok().map(|i| self.choices[i].1.as_str())
    }

    /// The raw value for a description of the value table.
    pub fn value_by_name(&self, name: &str) -> Option<u64> {
        self.choices.iter().find(|(_, description)| description == name).map(|(value, _)| *value)
    }

    /// `raw` sign-extended to 64 bits for signed signals, as is otherwise.
    pub fn sign_extend(&self, raw: u64) -> i64 {
        let raw = raw & self.mask;
        if self.kind == ValueKind::Signed && self.length < 64 {
            let unused = 64 - u32::from(self.length);
            ((raw << unused) as i64) >> unused
        } else {
            raw as i64
        }
    }

    fn raw_as_i128(&self, raw: u64) -> i128 {
        match self.kind {
            ValueKind::Signed => i128::from(self.sign_extend(raw)),
            _ => i128::from(raw & self.mask),
        }
    }

    /// Physical bit ids (byte · 8 + bit, LSB first) of the signal, one per bit.
    fn bit_ids(&self) -> impl Iterator<Item = usize> + '_ {
        let first = usize::from(self.first_bit);
        (first..first + usize::from(self.length)).map(move |pos| match self.byte_order {
            ByteOrder::Intel => pos,
            ByteOrder::Motorola => 8 * (pos / 8) + (7 - pos % 8),
        })
    }
}

/// One message, compiled.
#[derive(Debug, Clone, PartialEq)]
pub struct MessagePlan {
    pub name: String,
    /// 11- or 29-bit CAN ID, without the DBC's bit 31.
    pub id: u32,
    pub extended: bool,
    /// Payload length in bytes (the DBC's message size).
    pub len: usize,
    /// From the `GenMsgCycleTime` attribute; `None` when absent or 0.
    pub cycle_time_ms: Option<u32>,
    pub transmitter: Option<String>,
    pub comment: Option<String>,
    pub signals: Vec<SignalPlan>,
    /// The file (or other origin) that defined the message.
    pub origin: String,
    /// Bits that no signal uses; J1939 sends them as ones.
    unused: [u8; MAX_PAYLOAD],
}

impl MessagePlan {
    /// Compiles a message of `dbc`: its signals with their value tables,
    /// comments and float types, and its cycle time.
    ///
    /// `raw_id` is the ID as the `BO_` line writes it, when known: can-dbc
    /// keeps only the low 16 bits of a standard ID, so 0x10000400 written
    /// without bit 31 would otherwise pass as 0x400.
    pub fn compile(
        msg: &can_dbc::Message,
        dbc: &can_dbc::Dbc,
        raw_id: Option<u64>,
    ) -> Result<MessagePlan, CodecError> {
        let fail = |problem| CodecError::Message { message: msg.name.clone(), problem };
        let (id, extended) = match msg.id {
            can_dbc::MessageId::Standard(truncated) => {
                let raw = raw_id.unwrap_or(u64::from(truncated));
                if raw > 0x7FF {
                    return Err(fail(PlanError::StandardId(raw)));
                }
                (raw as u32, false)
            }
            can_dbc::MessageId::Extended(id) => {
                // Bits 29 and 30 of the BO_ number are not part of any CAN
                // ID: can-dbc masks them off; refuse rather than guess.
                if let Some(raw) = raw_id
                    && raw & 0x6000_0000 != 0
                {
                    return Err(fail(PlanError::ExtendedId(raw)));
                }
                (id, true)
            }
        };
        let len = match usize::try_from(msg.size) {
            Ok(n) if n <= MAX_PAYLOAD => n,
            _ => return Err(fail(PlanError::Size(msg.size))),
        };
        let in_message = |e| CodecError::InMessage { message: msg.name.clone(), inner: Box::new(e) };
        let mut signals: Vec<SignalPlan> = Vec::with_capacity(msg.signals.len());
        for sig in &msg.signals {
            let mut plan = SignalPlan::compile(sig).map_err(in_message)?;
            let signal_fail = |problem| in_message(CodecError::Signal { signal: sig.name.clone(), problem });
            if plan.bytes_needed > len {
                return Err(signal_fail(PlanError::DoesNotFit {
                    start_bit: sig.start_bit,
                    first: usize::from(plan.first_bit),
                    last: usize::from(plan.first_bit) + usize::from(plan.length) - 1,
                    size: len,
                }));
            }
            if signals.iter().any(|s| s.dbc_name == sig.name) {
                return Err(signal_fail(PlanError::DuplicateSignal));
            }
            match dbc.extended_value_type_for_signal(msg.id, &sig.name) {
                Some(can_dbc::SignalExtendedValueType::IEEEfloat32Bit) => {
                    plan.set_float(ValueKind::Float32, 32).map_err(signal_fail)?;
                }
                Some(can_dbc::SignalExtendedValueType::IEEEdouble64bit) => {
                    plan.set_float(ValueKind::Float64, 64).map_err(signal_fail)?;
                }
                Some(can_dbc::SignalExtendedValueType::SignedOrUnsignedInteger) | None => {}
            }
            if let Some(table) = dbc.value_descriptions_for_signal(msg.id, &sig.name) {
                let mut choices: Vec<(u64, String)> =
                    table.iter().map(|d| ((d.id as u64) & plan.mask, d.description.clone())).collect();
                choices.sort_by_key(|(value, _)| *value);
                choices.dedup_by_key(|(value, _)| *value);
                plan.choices = choices;
            }
            plan.comment = dbc.signal_comment(msg.id, &sig.name).map(str::to_owned);
            if let Some(can_dbc::AttributeValue::String(long)) =
                dbc.signal_attribute(msg.id, &sig.name, "SystemSignalLongSymbol")
                && !long.is_empty()
            {
                // As written, trailing blanks too, as cantools names it.
                plan.name = long.clone();
            }
            signals.push(plan);
        }
        // Multiplexing conditions, once every signal is known; then the
        // overlap check, which needs them.
        let mut conditions = Vec::with_capacity(signals.len());
        for i in 0..signals.len() {
            let levels = mux_levels(msg, dbc, &signals, i, 0).map_err(|problem| {
                in_message(CodecError::Signal { signal: signals[i].name.clone(), problem })
            })?;
            conditions.push(levels);
        }
        for (plan, levels) in signals.iter_mut().zip(conditions) {
            plan.mux = levels;
        }
        for (i, plan) in signals.iter().enumerate() {
            if let Some(other) = signals[..i].iter().find(|s| overlaps(s, plan)) {
                return Err(in_message(CodecError::Signal {
                    signal: plan.name.clone(),
                    problem: PlanError::Overlap(other.name.clone()),
                }));
            }
        }
        let mut unused = [0u8; MAX_PAYLOAD];
        unused[..len].fill(0xFF);
        for bit in signals.iter().flat_map(SignalPlan::bit_ids) {
            unused[bit / 8] &= !(1 << (bit % 8));
        }
        let cycle_time_ms = match dbc.resolved_message_attribute(msg.id, "GenMsgCycleTime") {
            Some(can_dbc::AttributeValue::Uint(v)) => u32::try_from(*v).ok(),
            Some(can_dbc::AttributeValue::Int(v)) => u32::try_from(*v).ok(),
            Some(can_dbc::AttributeValue::Double(v)) if *v >= 0.0 && *v < 4e9 => Some(v.round() as u32),
            _ => None,
        }
        .filter(|&ms| ms > 0);
        Ok(MessagePlan {
            name: msg.name.clone(),
            id,
            extended,
            len,
            cycle_time_ms,
            transmitter: msg.transmitter.clone(),
            comment: dbc.message_comment(msg.id).map(str::to_owned),
            signals,
            origin: String::new(),
            unused,
        })
    }

    /// The signal of this name (its long name, or the SG_ line's).
    pub fn signal(&self, name: &str) -> Option<&SignalPlan> {
        self.signals
            .iter()
            .find(|s| s.name == name)
            .or_else(|| self.signals.iter().find(|s| s.dbc_name == name))
    }

    /// The index of the signal of this name in [`MessagePlan::signals`].
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    /// The ID as a DBC file writes it: bit 31 set for extended IDs.
    pub fn dbc_id(&self) -> u32 {
        if self.extended { self.id | 1 << 31 } else { self.id }
    }

    /// The J1939 parameter group number of an extended ID.
    pub fn pgn(&self) -> Option<u32> {
        self.extended.then(|| j1939_pgn(self.id))
    }

    /// Prepares a frame for encoding: bits that no signal uses become 1
    /// (J1939), signal bits 0. Writes `data[..len]` only.
    pub fn init_frame(&self, data: &mut [u8]) {
        let n = data.len().min(self.len);
        data[..n].copy_from_slice(&self.unused[..n]);
    }
}

/// The multiplexing condition of signal `i`: its own level (from
/// `SG_MUL_VAL_` when the DBC has one for it, else the message's one `M`
/// signal with the `mN` value), then its multiplexor's levels, and so on.
fn mux_levels(
    msg: &can_dbc::Message,
    dbc: &can_dbc::Dbc,
    signals: &[SignalPlan],
    i: usize,
    depth: usize,
) -> Result<Vec<MuxLevel>, PlanError> {
    let value = match signals[i].multiplex {
        Multiplex::Plain | Multiplex::Multiplexor => return Ok(Vec::new()),
        Multiplex::MultiplexedBy(v) | Multiplex::MultiplexorMultiplexedBy(v) => v,
    };
    if depth >= MAX_MUX_DEPTH {
        return Err(PlanError::MuxDepth);
    }
    let mut direct: Vec<(usize, Vec<(u64, u64)>)> = Vec::new();
    for entry in dbc
        .extended_multiplex
        .iter()
        .filter(|e| e.message_id == msg.id && e.signal_name == signals[i].dbc_name)
    {
        // The multiplexor SG_MUL_VAL_ names is taken at its word, even when
        // its SG_ line lacks the `M` (opendbc's vw_pq.dbc writes `m`).
        let j = signals
            .iter()
            .position(|s| {
                s.dbc_name == entry.multiplexor_signal_name
                    && s.kind != ValueKind::Float32
                    && s.kind != ValueKind::Float64
            })
            .ok_or_else(|| PlanError::UnknownMultiplexor(entry.multiplexor_signal_name.clone()))?;
        let mut ranges: Vec<(u64, u64)> = entry
            .mappings
            .iter()
            .map(|m| (m.min_value.min(m.max_value), m.max_value.max(m.min_value)))
            .collect();
        if ranges.is_empty() {
            ranges.push((value, value));
        }
        direct.push((j, ranges));
    }
    if direct.is_empty() {
        let mut switches = signals.iter().enumerate().filter(|(_, s)| s.multiplex == Multiplex::Multiplexor);
        match (switches.next(), switches.next()) {
            (Some((j, _)), None) => direct.push((j, vec![(value, value)])),
            _ => return Err(PlanError::NoMultiplexor(value)),
        }
    }
    let mut levels = Vec::new();
    for (j, ranges) in direct {
        if j == i {
            return Err(PlanError::MuxDepth);
        }
        let mut multiplexor = signals[j].clone();
        multiplexor.mux.clear();
        levels.push(MuxLevel { multiplexor, ranges });
        levels.extend(mux_levels(msg, dbc, signals, j, depth + 1)?);
    }
    Ok(levels)
}

/// Whether two signals' conditions exclude each other: some multiplexor
/// must hold values from two disjoint sets.
fn exclusive(a: &SignalPlan, b: &SignalPlan) -> bool {
    a.mux.iter().any(|la| {
        b.mux.iter().any(|lb| {
            la.multiplexor.name == lb.multiplexor.name
                && !la.ranges.iter().any(|&(l1, h1)| lb.ranges.iter().any(|&(l2, h2)| l1 <= h2 && l2 <= h1))
        })
    })
}

/// Whether two signals of a message can be present together and share bits.
fn overlaps(a: &SignalPlan, b: &SignalPlan) -> bool {
    !exclusive(a, b) && a.bit_ids().any(|bit| b.bit_ids().any(|other| other == bit))
}

/// The parameter group number of a 29-bit J1939 ID: PDU1 formats (PF < 240)
/// carry a destination address in PS, which is not part of the PGN.
pub fn j1939_pgn(id: u32) -> u32 {
    let pgn = (id >> 8) & 0x3_FFFF;
    if (pgn >> 8) & 0xFF < 240 { pgn & 0x3_FF00 } else { pgn }
}

/// Why a message was left out of a [`Database`] (see [`LeftOut`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum LeftOutKind {
    /// Longer than 64 bytes: a J1939 multi-packet parameter group.
    TooLong,
    /// A signal longer than 64 bits (a J1939 text field, say).
    LongSignal,
    /// A standard ID that does not fit 11 bits.
    StandardId,
    /// An extended BO_ number with bits 29 or 30 set.
    ExtendedId,
    /// Two signals that share bits while both can be present.
    Overlap,
    /// A signal with bits outside the message's frame.
    OutsideFrame,
    /// The same ID or name already defined, differently.
    Duplicate,
    /// Anything else the codec does not take (a zero factor, a float of
    /// the wrong length, a multiplexed signal without multiplexor, ...).
    Other,
}

impl LeftOutKind {
    fn describe(self) -> &'static str {
        match self {
            LeftOutKind::TooLong => "longer than 64 bytes",
            LeftOutKind::LongSignal => "signals longer than 64 bits",
            LeftOutKind::StandardId => "a standard ID over 11 bits",
            LeftOutKind::ExtendedId => "an extended ID over 29 bits",
            LeftOutKind::Overlap => "overlapping signals",
            LeftOutKind::OutsideFrame => "signals outside the frame",
            LeftOutKind::Duplicate => "a second, different definition of an ID or name",
            LeftOutKind::Other => "constructs the codec does not take",
        }
    }

    fn of(e: &CodecError) -> LeftOutKind {
        match e {
            CodecError::InMessage { inner, .. } | CodecError::InFile { inner, .. } => LeftOutKind::of(inner),
            CodecError::Message { problem, .. } | CodecError::Signal { problem, .. } => match problem {
                PlanError::Size(_) => LeftOutKind::TooLong,
                PlanError::Length(_) => LeftOutKind::LongSignal,
                PlanError::StandardId(_) => LeftOutKind::StandardId,
                PlanError::ExtendedId(_) => LeftOutKind::ExtendedId,
                PlanError::Overlap(_) => LeftOutKind::Overlap,
                PlanError::DoesNotFit { .. } | PlanError::StartBit(_) => LeftOutKind::OutsideFrame,
                _ => LeftOutKind::Other,
            },
            CodecError::DuplicateId { .. } | CodecError::DuplicateName { .. } => LeftOutKind::Duplicate,
            _ => LeftOutKind::Other,
        }
    }
}

/// A message of a DBC that the codec could not take. It is left out of
/// the database with a warning; a channel that uses it is a configuration
/// error that quotes `reason` (SPEC.md `check-config`).
#[derive(Debug, Clone, PartialEq)]
pub struct LeftOut {
    pub name: String,
    /// The frame (ID, extended) it claims, when that is a valid one.
    pub frame: Option<(u32, bool)>,
    pub origin: String,
    pub kind: LeftOutKind,
    /// The one-line reason, naming the file, message and signal.
    pub reason: String,
}

/// Every message of one or more DBC files, compiled, and the messages that
/// could not be.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Database {
    messages: Vec<MessagePlan>,
    left_out: Vec<LeftOut>,
}

impl Database {
    /// Reads, compiles and merges DBC files. The same message in two files
    /// is fine; the same ID, or the same name, defined differently leaves
    /// the later definition out (see [`Database::left_out`]).
    pub fn load(paths: &[PathBuf]) -> Result<Database, CodecError> {
        let mut db = Database::default();
        for path in paths {
            db.merge(Database::load_file(path)?);
        }
        Ok(db)
    }

    /// Reads and compiles one DBC file (UTF-8, or Windows-1252 as DBC
    /// editors write it).
    pub fn load_file(path: &Path) -> Result<Database, CodecError> {
        let origin = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|err| CodecError::Read { path: path.to_path_buf(), err })?;
        let text = match std::str::from_utf8(&bytes) {
            Ok(text) => Cow::Borrowed(text),
            Err(_) => {
                can_dbc::decode_cp1252(&bytes).ok_or(CodecError::Encoding { origin: origin.clone() })?
            }
        };
        Database::from_str(&text, &origin)
    }

    /// Compiles DBC text; `origin` names it in errors (a path, or
    /// "<bundled>"). Only a file that is not DBC at all is an error; a
    /// message the codec cannot take is left out (see [`Database::left_out`]).
    pub fn from_str(text: &str, origin: &str) -> Result<Database, CodecError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| dbc_error(&e, origin))?;
        let raw_ids = raw_message_ids(text);
        let mut db = Database::default();
        for msg in &dbc.messages {
            if msg.name == INDEPENDENT_SIGNALS_MESSAGE {
                continue;
            }
            let raw_id = raw_ids.get(msg.name.as_str()).and_then(|ids| {
                ids.iter().copied().find(|&raw| match msg.id {
                    can_dbc::MessageId::Standard(low) => raw as u16 == low && raw & (1 << 31) == 0,
                    can_dbc::MessageId::Extended(id) => raw & 0x1FFF_FFFF == u64::from(id),
                })
            });
            match MessagePlan::compile(msg, &dbc, raw_id) {
                Ok(mut plan) => {
                    plan.origin = origin.to_owned();
                    db.add(plan);
                }
                Err(e) => {
                    let frame = match msg.id {
                        can_dbc::MessageId::Standard(_) => {
                            raw_id.filter(|&raw| raw <= 0x7FF).map(|raw| (raw as u32, false))
                        }
                        can_dbc::MessageId::Extended(id) => Some((id, true)),
                    };
                    db.left_out.push(LeftOut {
                        name: msg.name.clone(),
                        frame,
                        origin: origin.to_owned(),
                        kind: LeftOutKind::of(&e),
                        reason: format!("{origin}: {e}"),
                    });
                }
            }
        }
        Ok(db)
    }

    /// Adds the messages of `other`, under the rules of [`Database::load`].
    pub fn merge(&mut self, other: Database) {
        self.left_out.extend(other.left_out);
        for plan in other.messages {
            self.add(plan);
        }
    }

    fn add(&mut self, plan: MessagePlan) {
        let same_frame = |m: &&MessagePlan| m.id == plan.id && m.extended == plan.extended;
        let conflict = if let Some(first) = self.messages.iter().find(same_frame) {
            if same_definition(first, &plan) {
                return;
            }
            CodecError::DuplicateId {
                origin: plan.origin.clone(),
                first_origin: first.origin.clone(),
                name: plan.name.clone(),
                id: plan.id,
            }
        } else if let Some(first) = self.messages.iter().find(|m| m.name == plan.name) {
            CodecError::DuplicateName {
                origin: plan.origin.clone(),
                first_origin: first.origin.clone(),
                name: plan.name.clone(),
                id: plan.id,
                first_id: first.id,
            }
        } else {
            self.messages.push(plan);
            return;
        };
        self.left_out.push(LeftOut {
            name: plan.name.clone(),
            frame: Some((plan.id, plan.extended)),
            origin: plan.origin.clone(),
            kind: LeftOutKind::Duplicate,
            reason: conflict.to_string(),
        });
    }

    /// The messages that could not be compiled, or clashed with an earlier
    /// definition, in file order.
    pub fn left_out(&self) -> &[LeftOut] {
        &self.left_out
    }

    /// What was left out, one line per kind: the count and the first few
    /// names. Empty when nothing was.
    pub fn left_out_summary(&self) -> Vec<String> {
        const SHOWN: usize = 4;
        let mut kinds: Vec<LeftOutKind> = self.left_out.iter().map(|l| l.kind).collect();
        kinds.sort();
        kinds.dedup();
        kinds
            .into_iter()
            .map(|kind| {
                let names: Vec<&str> =
                    self.left_out.iter().filter(|l| l.kind == kind).map(|l| l.name.as_str()).collect();
                let mut shown = names.iter().take(SHOWN).copied().collect::<Vec<_>>().join(", ");
                if names.len() > SHOWN {
                    shown.push_str(&format!(" and {} more", names.len() - SHOWN));
                }
                format!(
                    "left out {} DBC message{} with {}: {shown}",
                    names.len(),
                    if names.len() == 1 { "" } else { "s" },
                    kind.describe()
                )
            })
            .collect()
    }

    /// Why a message that a channel names cannot be used: it, or another
    /// definition of its frame, was left out.
    pub fn left_out_conflict(&self, name: &str, frame: Option<(u32, bool)>) -> Option<&LeftOut> {
        self.left_out.iter().find(|l| l.name == name || (frame.is_some() && l.frame == frame))
    }

    /// All messages, in file order.
    pub fn messages(&self) -> &[MessagePlan] {
        &self.messages
    }

    /// The message of this name.
    pub fn message(&self, name: &str) -> Option<&MessagePlan> {
        self.messages.iter().find(|m| m.name == name)
    }

    /// The message with this 11- or 29-bit ID (an extended one first, should
    /// a standard and an extended ID have the same number).
    pub fn message_by_id(&self, id: u32) -> Option<&MessagePlan> {
        self.message_by_frame(id, true).or_else(|| self.message_by_frame(id, false))
    }

    /// The message with this ID and frame format.
    pub fn message_by_frame(&self, id: u32, extended: bool) -> Option<&MessagePlan> {
        self.messages.iter().find(|m| m.id == id && m.extended == extended)
    }
}

/// Two definitions of one frame are the same if everything but the origin is.
fn same_definition(a: &MessagePlan, b: &MessagePlan) -> bool {
    MessagePlan { origin: String::new(), ..a.clone() } == MessagePlan { origin: String::new(), ..b.clone() }
}

/// The IDs of the `BO_` lines as written, by message name. can-dbc keeps
/// only the low 16 bits of a standard ID, so the codec reads the number
/// from the line itself to tell an oversized standard ID from a real one.
fn raw_message_ids(text: &str) -> std::collections::HashMap<&str, Vec<u64>> {
    let mut ids: std::collections::HashMap<&str, Vec<u64>> = std::collections::HashMap::new();
    for line in text.lines() {
        let Some(rest) = line.trim_start().strip_prefix("BO_") else { continue };
        if !rest.starts_with([' ', '\t']) {
            continue;
        }
        let rest = rest.trim_start();
        let digits = rest.find(|c: char| !c.is_ascii_digit()).unwrap_or(rest.len());
        let Ok(id) = rest[..digits].parse::<u64>() else { continue };
        let name = rest[digits..].trim_start();
        let name = &name[..name.find(|c: char| c == ':' || c.is_whitespace()).unwrap_or(name.len())];
        if !name.is_empty() {
            ids.entry(name).or_default().push(id);
        }
    }
    ids
}

/// One line for a can-dbc error, with the line and column of a syntax error.
fn dbc_error(e: &can_dbc::DbcError, origin: &str) -> CodecError {
    if let can_dbc::DbcError::Pest(pest) = e {
        // pest's report starts " --> LINE:COL"; its fields' types are not
        // re-exported, so read the position from there.
        let report = pest.to_string();
        let position = report
            .lines()
            .next()
            .and_then(|l| l.trim().strip_prefix("-->"))
            .and_then(|p| p.trim().rsplit_once(':').map(|(l, c)| (l.to_owned(), c.to_owned())))
            .and_then(|(l, c)| {
                let line = l.rsplit(':').next()?.parse().ok()?;
                Some((line, c.parse().ok()?))
            });
        if let Some((line, column)) = position {
            return CodecError::Syntax {
                origin: origin.to_owned(),
                line,
                column,
                expected: shorten(&pest.variant.message(), 120),
                text: shorten(pest.line().trim(), 80),
            };
        }
        return CodecError::Dbc {
            origin: origin.to_owned(),
            detail: shorten(&report.replace('\n', " "), 200),
        };
    }
    CodecError::Dbc { origin: origin.to_owned(), detail: e.to_string() }
}

/// `text` on one line, cut to about `max` characters.
fn shorten(text: &str, max: usize) -> String {
    let one_line: String = text.split_whitespace().collect::<Vec<_>>().join(" ");
    match one_line.char_indices().nth(max) {
        Some((cut, _)) => format!("{}...", &one_line[..cut]),
        None => one_line,
    }
}

/// CRC-8 SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF.
/// The check value of b"123456789" is 0x4B.
pub fn crc8_j1850(bytes: &[u8]) -> u8 {
    crc8_j1850_of(bytes.iter())
}

/// CRC-8 SAE J1850 over every byte of `data` but the one at `skip`, in
/// order: a checksum byte anywhere in its frame (the input's, checked by
/// the engine and the receiver, written by `ChannelPlan::input_frame`).
pub fn crc8_j1850_without(data: &[u8], skip: usize) -> u8 {
    crc8_j1850_of(data.iter().enumerate().filter(|&(i, _)| i != skip).map(|(_, b)| b))
}

fn crc8_j1850_of<'a>(bytes: impl Iterator<Item = &'a u8>) -> u8 {
    let crc = bytes.fold(0xFFu8, |crc, &b| CRC8_J1850_TABLE[usize::from(crc ^ b)]);
    crc ^ 0xFF
}

const CRC8_J1850_TABLE: [u8; 256] = {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x1D } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// All ones in the low `bits` bits, for 0..=64.
fn low_mask(bits: u32) -> u64 {
    if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 }
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

/// `x` as an integer, if it is one that f64 holds exactly.
fn exact_integer(x: f64) -> Option<i128> {
    (x.fract() == 0.0 && x.abs() <= 9_007_199_254_740_992.0).then_some(x as i128)
}

/// `as` saturates (and maps NaN to 0), which is what the range code wants.
fn float_to_i128(x: f64) -> i128 {
    x as i128
}

impl SignalPlan {
    fn set_float(&mut self, kind: ValueKind, bits: u8) -> Result<(), PlanError> {
        if self.length != bits {
            return Err(PlanError::FloatLength {
                kind: if bits == 32 { "float32" } else { "float64" },
                bits,
                length: self.length,
            });
        }
        self.kind = kind;
        self.compute_raw_range();
        Ok(())
    }
}

impl fmt::Display for ByteOrder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ByteOrder::Intel => "Intel",
            ByteOrder::Motorola => "Motorola",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-message DBC with the given signal lines.
    fn dbc_with(size: usize, signals: &[&str]) -> String {
        let mut text =
            format!("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\n\nBO_ 2566852653 Test: {size} ECU\n");
        for s in signals {
            text.push_str(&format!(" SG_ {s} Vector__XXX\n"));
        }
        text.push('\n');
        text
    }

    fn plan(signal: &str) -> SignalPlan {
        let db = Database::from_str(&dbc_with(8, &[signal]), "test.dbc").expect("valid DBC");
        db.messages()[0].signals[0].clone()
    }

    #[test]
    fn intel_16_bit_reads_little_endian_bytes() {
        let s = plan("A : 0|16@1+ (1,0) [0|65535] \"\"");
        assert_eq!(s.extract_raw(&[0x34, 0x12, 0, 0, 0, 0, 0, 0]), 0x1234);
    }

    #[test]
    fn intel_signal_across_a_byte_boundary_at_an_odd_bit() {
        // bits 4..=15: the high nibble of byte 0, then all of byte 1.
        let s = plan("A : 4|12@1+ (1,0) [0|4095] \"\"");
        assert_eq!(s.extract_raw(&[0xA5, 0xBC, 0, 0, 0, 0, 0, 0]), 0xBCA);
        let mut data = [0xFFu8; 8];
        s.encode_raw(0x123, &mut data);
        assert_eq!(data[..2], [0x3F, 0x12]);
        assert_eq!(data[2..], [0xFF; 6]);
    }

    #[test]
    fn motorola_16_bit_reads_big_endian_bytes() {
        let s = plan("A : 7|16@0+ (1,0) [0|65535] \"\"");
        assert_eq!(s.extract_raw(&[0x12, 0x34, 0, 0, 0, 0, 0, 0]), 0x1234);
    }

    #[test]
    fn motorola_start_bit_is_the_msb_in_sawtooth_numbering() {
        // Start bit 3 is bit 3 of byte 0: the low nibble of byte 0 holds the
        // four most significant bits, byte 1 the eight below them.
        let s = plan("A : 3|12@0+ (1,0) [0|4095] \"\"");
        assert_eq!(s.extract_raw(&[0xA5, 0xBC, 0, 0, 0, 0, 0, 0]), 0x5BC);
        let mut data = [0u8; 8];
        s.encode_raw(0xABC, &mut data);
        assert_eq!(data[..3], [0x0A, 0xBC, 0x00]);
        // Start bit 52 (byte 6, bit 4) with 10 bits: byte 6 bits 4..0, then
        // the top 5 bits of byte 7.
        let s = plan("B : 52|10@0+ (1,0) [0|1023] \"\"");
        let mut data = [0u8; 8];
        s.encode_raw(0x3FF, &mut data);
        assert_eq!(data, [0, 0, 0, 0, 0, 0, 0x1F, 0xF8]);
    }

    #[test]
    fn full_64_bit_signals_in_both_orders() {
        let data = [1, 2, 3, 4, 5, 6, 7, 8];
        let intel = plan("A : 0|64@1+ (1,0) [0|0] \"\"");
        assert_eq!(intel.extract_raw(&data), 0x0807_0605_0403_0201);
        let motorola = plan("A : 7|64@0+ (1,0) [0|0] \"\"");
        assert_eq!(motorola.extract_raw(&data), 0x0102_0304_0506_0708);
        let mut out = [0u8; 8];
        motorola.encode_raw(0x0102_0304_0506_0708, &mut out);
        assert_eq!(out, data);
    }

    #[test]
    fn signed_signal_is_sign_extended_before_scaling() {
        let s = plan("A : 8|8@1- (0.5,0) [-64|63.5] \"\"");
        assert_eq!(s.decode(&[0, 0xFE, 0, 0, 0, 0, 0, 0]), -1.0);
        let mut data = [0u8; 8];
        s.encode(-64.0, &mut data);
        assert_eq!(data[1], 0x80);
        let s = plan("T : 47|16@0- (0.1,0) [-50|150] \"degC\"");
        let mut data = [0u8; 8];
        s.encode(-20.5, &mut data);
        assert_eq!(data[5..7], [0xFF, 0x33]); // −205 = 0xFF33
        assert!((s.decode(&data) - -20.5).abs() < 1e-12);
    }

    #[test]
    fn factor_and_offset_scale_the_raw_value() {
        // J1939 temperature: 0.03125 °C/bit, −273 °C offset.
        let s = plan("T : 0|16@1+ (0.03125,-273) [-273|1734.96875] \"degC\"");
        assert_eq!(s.decode(&[0x60, 0x26, 0, 0, 0, 0, 0, 0]), 34.0);
        let mut data = [0u8; 8];
        s.encode(34.0, &mut data);
        assert_eq!(data[..2], [0x60, 0x26]);
    }

    #[test]
    fn encode_rounds_to_nearest_with_ties_to_even() {
        let s = plan("A : 0|8@1+ (1,0) [0|250] \"\"");
        assert_eq!(s.physical_to_raw(2.4), 2);
        assert_eq!(s.physical_to_raw(2.6), 3);
        assert_eq!(s.physical_to_raw(2.5), 2);
        assert_eq!(s.physical_to_raw(3.5), 4);
    }

    #[test]
    fn encode_saturates_to_the_dbc_range_below_not_available() {
        let s = plan("P : 0|16@1+ (0.05,0) [0|3212.75] \"kPa\"");
        assert_eq!(s.raw_range(), (0, 0xFAFF));
        assert_eq!(s.physical_to_raw(1e9), 0xFAFF);
        assert_eq!(s.physical_to_raw(f64::INFINITY), 0xFAFF);
        assert_eq!(s.physical_to_raw(-5.0), 0);
        assert_eq!(s.physical_to_raw(f64::NAN), 0xFFFF);
        let mut data = [0u8; 8];
        s.encode_not_available(&mut data);
        assert_eq!(data[..2], [0xFF, 0xFF]);
        // Without a range the representable range is the limit.
        let s = plan("Q : 0|4@1- (1,0) [0|0] \"\"");
        assert_eq!(s.physical_to_raw(100.0), 0x7);
        assert_eq!(s.physical_to_raw(-100.0), 0x8);
    }

    #[test]
    fn decode_checked_classifies_j1939_indicators_above_the_range() {
        let s = plan("P : 0|16@1+ (0.05,0) [0|3212.75] \"kPa\"");
        let frame = |raw: u16| {
            let mut d = [0u8; 8];
            d[..2].copy_from_slice(&raw.to_le_bytes());
            d
        };
        assert_eq!(s.decode_checked(&frame(0xFAFF)), Ok(0xFAFF as f64 * 0.05));
        assert_eq!(s.decode_checked(&frame(0xFB00)), Err(DecodeFault::OutOfRange));
        assert_eq!(s.decode_checked(&frame(0xFE12)), Err(DecodeFault::Error));
        assert_eq!(s.decode_checked(&frame(0xFF00)), Err(DecodeFault::NotAvailable));
        assert_eq!(s.decode_checked(&frame(0xFFFF)), Err(DecodeFault::NotAvailable));
        assert_eq!(s.decode_checked(&[0x10]), Err(DecodeFault::Truncated));
        // A counter whose range covers all ones keeps 15 valid.
        let c = plan("C : 0|4@1+ (1,0) [0|15] \"\"");
        assert!(c.is_not_available(15));
        assert_eq!(c.decode_checked(&[0x0F, 0, 0, 0, 0, 0, 0, 0]), Ok(15.0));
        // A 3-bit phase with range [0|3]: 7 not available, 6 error, 4 out.
        let p = plan("Ph : 0|3@1+ (1,0) [0|3] \"\"");
        assert_eq!(p.decode_checked(&[7, 0, 0, 0, 0, 0, 0, 0]), Err(DecodeFault::NotAvailable));
        assert_eq!(p.decode_checked(&[6, 0, 0, 0, 0, 0, 0, 0]), Err(DecodeFault::Error));
        assert_eq!(p.decode_checked(&[4, 0, 0, 0, 0, 0, 0, 0]), Err(DecodeFault::OutOfRange));
        // Below the range is out of range, never an indicator.
        let t = plan("T : 0|8@1+ (1,-40) [-20|210] \"degC\"");
        assert_eq!(t.decode_checked(&[10, 0, 0, 0, 0, 0, 0, 0]), Err(DecodeFault::OutOfRange));
        assert_eq!(t.decode_checked(&[0xFE, 0, 0, 0, 0, 0, 0, 0]), Err(DecodeFault::Error));
    }

    #[test]
    fn j1939_indicator_patterns_by_length() {
        let s8 = plan("A : 0|8@1+ (1,0) [0|250] \"\"");
        assert!(s8.is_not_available(0xFF) && s8.is_error(0xFE) && !s8.is_error(0xFD));
        let s32 = plan("A : 0|32@1+ (1,0) [0|4211081215] \"\"");
        assert!(s32.is_not_available(0xFF00_0000) && s32.is_error(0xFE12_3456));
        assert_eq!(s32.raw_range(), (0, 0xFAFF_FFFF));
        let s2 = plan("A : 0|2@1+ (1,0) [0|1] \"\"");
        assert!(s2.is_not_available(3) && s2.is_error(2) && !s2.is_error(1));
        let s1 = plan("A : 0|1@1+ (1,0) [0|1] \"\"");
        assert!(!s1.is_not_available(1) && !s1.is_error(0));
        let signed = plan("A : 0|8@1- (1,0) [-100|100] \"\"");
        assert!(!signed.is_not_available(0xFF));
    }

    #[test]
    fn short_slices_read_zero_and_are_not_written() {
        let s = plan("A : 8|16@1+ (1,0) [0|65535] \"\"");
        assert_eq!(s.extract_raw(&[0xFF, 0x34]), 0x34);
        let mut data = [0u8; 2];
        s.encode_raw(0xABCD, &mut data);
        assert_eq!(data, [0, 0xCD]);
    }

    #[test]
    fn crc8_j1850_check_value() {
        assert_eq!(crc8_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_j1850(&[]), 0x00);
    }

    #[test]
    fn value_tables_and_cycle_time_come_from_the_dbc() {
        let mut text = dbc_with(8, &["Phase : 0|3@1+ (1,0) [0|3] \"\"", "N : 8|8@1- (1,0) [0|0] \"\""]);
        text.push_str("BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n");
        text.push_str("BA_DEF_DEF_ \"GenMsgCycleTime\" 0;\n");
        text.push_str("BA_ \"GenMsgCycleTime\" BO_ 2566852653 10;\n");
        text.push_str("VAL_ 2566852653 Phase 0 \"Released\" 7 \"NotAvailable\" ;\n");
        text.push_str("VAL_ 2566852653 N -1 \"Minus\" 1 \"One\" ;\n");
        let db = Database::from_str(&text, "t.dbc").expect("valid DBC");
        let m = db.message("Test").expect("message");
        assert_eq!((m.id, m.extended, m.len), (0x18FF_102D, true, 8));
        assert_eq!(m.cycle_time_ms, Some(10));
        assert_eq!(m.pgn(), Some(0xFF10));
        let phase = m.signal("Phase").expect("signal");
        assert_eq!(phase.value_name(7), Some("NotAvailable"));
        assert_eq!(phase.value_name(5), None);
        assert_eq!(phase.value_by_name("Released"), Some(0));
        assert_eq!(m.signal("N").and_then(|s| s.value_name(0xFF)), Some("Minus"));
        assert!(db.message_by_id(0x18FF_102D).is_some());
        let mut frame = [0u8; 8];
        m.init_frame(&mut frame);
        assert_eq!(frame, [0xF8, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
    }

    /// The reason a one-message DBC's message was left out.
    fn left_out_reason(text: &str, origin: &str) -> String {
        let db = Database::from_str(text, origin).expect("DBC text");
        assert!(db.messages().is_empty(), "the message should have been left out");
        db.left_out()[0].reason.clone()
    }

    #[test]
    fn float_signals_use_ieee_bits() {
        let mut text = dbc_with(8, &["F : 0|32@1- (1,0) [0|0] \"\"", "D : 32|32@1+ (2,1) [0|0] \"\""]);
        text.push_str("SIG_VALTYPE_ 2566852653 F : 1;\n");
        let db = Database::from_str(&text, "f.dbc").expect("valid DBC");
        let s = db.messages()[0].signal("F").expect("signal");
        assert_eq!(s.kind(), ValueKind::Float32);
        let mut data = [0u8; 8];
        s.encode(1.5, &mut data);
        assert_eq!(data[..4], 1.5f32.to_le_bytes());
        assert_eq!(s.decode(&data), 1.5);
        text.push_str("SIG_VALTYPE_ 2566852653 D : 2;\n");
        assert_eq!(
            left_out_reason(&text, "f.dbc"),
            "f.dbc: message Test: signal D: a float64 signal must be 64 bits long, not 32"
        );
    }

    #[test]
    fn layout_errors_leave_the_message_out_naming_the_file_message_and_signal() {
        let text = dbc_with(8, &["A : 60|8@1+ (1,0) [0|0] \"\""]);
        assert_eq!(
            left_out_reason(&text, "x.dbc"),
            "x.dbc: message Test: signal A: bits 60..=67 (start bit 60) do not fit in a 8-byte frame"
        );
        let text = dbc_with(8, &["A : 0|8@1+ (1,0) [0|0] \"\"", "B : 7|4@1+ (1,0) [0|0] \"\""]);
        assert_eq!(
            left_out_reason(&text, "x.dbc"),
            "x.dbc: message Test: signal B: shares bits with signal A"
        );
        let text = dbc_with(8, &["A : 0|8@1+ (0,0) [0|0] \"\""]);
        assert_eq!(
            left_out_reason(&text, "x.dbc"),
            "x.dbc: message Test: signal A: factor 0 is not a finite, non-zero number"
        );
    }

    #[test]
    fn unusable_messages_are_left_out_and_the_rest_kept() {
        // A J1939 multi-packet group of 1785 bytes, an overlap and a bad
        // layout among good messages: the good ones compile, the others
        // are counted by kind with their names.
        let text = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\n\
            BO_ 2566852653 Good: 8 ECU\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n\
            BO_ 2565799678 BigTP: 1785 ECU\n SG_ B : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n\
            BO_ 2566852654 Overlap: 8 ECU\n SG_ C : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n SG_ D : 4|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n\
            BO_ 2566852655 Outside: 2 ECU\n SG_ E : 8|16@1+ (1,0) [0|0] \"\" Vector__XXX\n\n\
            BO_ 2566852656 AlsoBig: 100 ECU\n SG_ F : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n";
        let db = Database::from_str(text, "j.dbc").expect("DBC");
        assert_eq!(db.messages().iter().map(|m| m.name.as_str()).collect::<Vec<_>>(), ["Good"]);
        let kinds: Vec<_> = db.left_out().iter().map(|l| (l.name.as_str(), l.kind)).collect();
        assert_eq!(
            kinds,
            [
                ("BigTP", LeftOutKind::TooLong),
                ("Overlap", LeftOutKind::Overlap),
                ("Outside", LeftOutKind::OutsideFrame),
                ("AlsoBig", LeftOutKind::TooLong)
            ]
        );
        assert_eq!(
            db.left_out_summary(),
            [
                "left out 2 DBC messages with longer than 64 bytes: BigTP, AlsoBig",
                "left out 1 DBC message with overlapping signals: Overlap",
                "left out 1 DBC message with signals outside the frame: Outside",
            ]
        );
        assert_eq!(db.left_out()[1].frame, Some((0x18FF_102E, true)));
    }

    #[test]
    fn standard_id_over_11_bits_is_read_from_the_bo_line_and_left_out() {
        // 0x10000400 without bit 31: can-dbc keeps 0x400, which must never
        // be matched; 0x900 is refused by name too; 0x400 itself is fine.
        let text = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\n\
            BO_ 268436480 Wide: 8 ECU\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n\
            BO_ 2304 Over: 8 ECU\n SG_ B : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n\
            BO_ 1025 Fine: 8 ECU\n SG_ C : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n";
        let db = Database::from_str(text, "s.dbc").expect("DBC");
        assert!(db.message_by_frame(0x400, false).is_none());
        assert_eq!(db.message("Fine").map(|m| (m.id, m.extended)), Some((0x401, false)));
        let reasons: Vec<&str> = db.left_out().iter().map(|l| l.reason.as_str()).collect();
        assert_eq!(
            reasons,
            [
                "s.dbc: message Wide: standard ID 0x10000400 does not fit in 11 bits (a 29-bit ID is written with bit 31 set)",
                "s.dbc: message Over: standard ID 0x900 does not fit in 11 bits (a 29-bit ID is written with bit 31 set)",
            ]
        );
        assert!(db.left_out().iter().all(|l| l.kind == LeftOutKind::StandardId && l.frame.is_none()));
    }

    #[test]
    fn an_extended_bo_number_with_bits_29_or_30_set_is_left_out() {
        // 0xC0000400: bit 31 (extended) and bit 30; can-dbc would keep 0x400.
        let text = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\n\
            BO_ 3221226496 Odd: 8 ECU\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n";
        let db = Database::from_str(text, "e.dbc").expect("DBC");
        assert!(db.messages().is_empty());
        assert_eq!(db.left_out()[0].kind, LeftOutKind::ExtendedId);
        assert_eq!(
            db.left_out()[0].reason,
            "e.dbc: message Odd: BO_ ID 0xC0000400 has bits 29 or 30 set: no 29-bit ID"
        );
    }

    /// A message with multiplexor `Mux` (bits 0..8) and `P0`/`P1` sharing
    /// bits 8..24 under mux values 0 and 1.
    fn simple_mux() -> MessagePlan {
        let text = dbc_with(
            8,
            &[
                "Mux M : 0|8@1+ (1,0) [0|0] \"\"",
                "P0 m0 : 8|16@1+ (0.05,0) [0|3212.75] \"kPa\"",
                "P1 m1 : 8|16@1+ (1,0) [0|0] \"\"",
                "Plain : 24|8@1+ (1,0) [0|0] \"\"",
            ],
        );
        let db = Database::from_str(&text, "m.dbc").expect("valid DBC");
        assert!(db.left_out().is_empty(), "{:?}", db.left_out());
        db.messages()[0].clone()
    }

    #[test]
    fn simple_multiplexed_signal_is_selected_by_its_multiplexor_value() {
        let m = simple_mux();
        let p0 = m.signal("P0").expect("P0");
        let p1 = m.signal("P1").expect("P1");
        let plain = m.signal("Plain").expect("Plain");
        let frame0 = [0, 0x10, 0x27, 0, 0, 0, 0, 0];
        let frame1 = [1, 0x10, 0x27, 0, 0, 0, 0, 0];
        assert!(p0.is_selected(&frame0) && !p0.is_selected(&frame1));
        assert!(p1.is_selected(&frame1) && !p1.is_selected(&frame0));
        assert!(plain.is_selected(&frame0) && plain.is_selected(&frame1));
        assert_eq!(p0.describe_condition(), "when Mux in 0");
        assert_eq!(plain.describe_condition(), "in every frame");
    }

    #[test]
    fn extended_multiplexing_with_ranges_and_two_levels() {
        // Outer (bits 0..4) selects Inner (m1M) for 1..=2 and 5; Inner
        // (bits 4..8) selects S (m3) for 3..=4.
        let mut text = dbc_with(
            8,
            &[
                "Outer M : 0|4@1+ (1,0) [0|0] \"\"",
                "Inner m1M : 4|4@1+ (1,0) [0|0] \"\"",
                "S m3 : 8|16@1+ (1,0) [0|0] \"\"",
                "T m0 : 8|16@1+ (1,0) [0|0] \"\"",
            ],
        );
        text.push_str("SG_MUL_VAL_ 2566852653 Inner Outer 1-2, 5-5;\n");
        text.push_str("SG_MUL_VAL_ 2566852653 S Inner 3-4;\n");
        text.push_str("SG_MUL_VAL_ 2566852653 T Outer 0-0;\n");
        let db = Database::from_str(&text, "x.dbc").expect("valid DBC");
        assert!(db.left_out().is_empty(), "{:?}", db.left_out());
        let m = &db.messages()[0];
        let s = m.signal("S").expect("S");
        assert_eq!(s.describe_condition(), "when Inner in 3..=4 and Outer in 1..=2,5");
        let frame = |outer: u8, inner: u8| [outer | inner << 4, 0, 0, 0, 0, 0, 0, 0];
        assert!(s.is_selected(&frame(1, 3)) && s.is_selected(&frame(2, 4)) && s.is_selected(&frame(5, 3)));
        assert!(!s.is_selected(&frame(0, 3)) && !s.is_selected(&frame(3, 3)) && !s.is_selected(&frame(1, 5)));
        let t = m.signal("T").expect("T");
        assert!(t.is_selected(&frame(0, 3)) && !t.is_selected(&frame(1, 3)));
    }

    #[test]
    fn multiplexed_signal_without_a_multiplexor_leaves_its_message_out() {
        let text = dbc_with(8, &["P0 m0 : 8|16@1+ (1,0) [0|0] \"\""]);
        assert_eq!(
            left_out_reason(&text, "n.dbc"),
            "n.dbc: message Test: signal P0: is multiplexed (m0) but the message has no single multiplexor (M) to select it"
        );
    }

    #[test]
    fn syntax_error_names_file_line_and_column() {
        let text = dbc_with(8, &["A : 0|8@1+ (1,0) [0|0] \"\""]).replace("BU_: ECU", "BU_: ECU\nBO_ oops");
        let err = Database::from_str(&text, "bad.dbc").expect_err("syntax error");
        let line = err.to_string();
        assert!(line.starts_with("bad.dbc:"), "{line}");
        assert!(!line.contains('\n'), "{line}");
        match err {
            CodecError::Syntax { line, .. } => assert_eq!(line, 8),
            other => panic!("expected a syntax error, got {other}"),
        }
    }

    #[test]
    fn merging_accepts_repeats_and_leaves_out_conflicting_ids_and_names() {
        let a = Database::from_str(&dbc_with(8, &["A : 0|8@1+ (1,0) [0|0] \"\""]), "a.dbc").expect("valid");
        let same =
            Database::from_str(&dbc_with(8, &["A : 0|8@1+ (1,0) [0|0] \"\""]), "b.dbc").expect("valid");
        let other =
            Database::from_str(&dbc_with(8, &["A : 0|16@1+ (1,0) [0|0] \"\""]), "c.dbc").expect("valid");
        let mut db = a.clone();
        db.merge(same);
        assert_eq!(db.messages().len(), 1);
        assert!(db.left_out().is_empty());
        db.merge(other);
        assert_eq!(db.messages().len(), 1);
        assert_eq!(
            db.left_out()[0].reason,
            "c.dbc: message Test (ID 0x18FF102D) is also defined, differently, in a.dbc"
        );
        assert!(db.left_out_conflict("Test", Some((0x18FF_102D, true))).is_some());
        let renamed = dbc_with(8, &["A : 0|8@1+ (1,0) [0|0] \"\""]).replace("2566852653", "2566852654");
        let mut db = a.clone();
        db.merge(Database::from_str(&renamed, "d.dbc").expect("valid"));
        assert!(db.left_out()[0].reason.starts_with("d.dbc: message name Test"), "{:?}", db.left_out());
    }

    #[test]
    fn missing_file_error_names_the_path() {
        let err = Database::load(&[PathBuf::from("/nonexistent/x.dbc")]).expect_err("missing");
        assert!(err.to_string().starts_with("/nonexistent/x.dbc: cannot read the DBC file"));
    }

    #[test]
    fn load_reads_windows_1252_and_names_the_file_of_a_syntax_error() {
        let dir = tempfile::tempdir().expect("temp dir");
        let good = dir.path().join("latin.dbc");
        let text = dbc_with(8, &["L : 0|16@1+ (1,0) [0|64255] \"\u{b5}s\""]);
        let cp1252: Vec<u8> = text.chars().map(|c| c as u8).collect();
        std::fs::write(&good, cp1252).expect("write");
        let bad = dir.path().join("bad.dbc");
        std::fs::write(&bad, text.replace("BS_:", "BS_:\nSG_ stray")).expect("write");
        let db = Database::load(std::slice::from_ref(&good)).expect("Windows-1252 DBC");
        assert_eq!(db.messages()[0].signals[0].unit(), "\u{b5}s");
        let err = Database::load(&[good, bad.clone()]).expect_err("syntax error");
        let line = err.to_string();
        assert!(line.starts_with(&format!("{}:6:1: DBC syntax error", bad.display())), "{line}");
    }

    #[test]
    fn j1939_pgn_drops_the_destination_of_pdu1() {
        assert_eq!(j1939_pgn(0x18FF_102D), 0xFF10);
        assert_eq!(j1939_pgn(0x0CEF_2D80), 0xEF00);
        assert_eq!(j1939_pgn(0x18FE_F100), 0xFEF1);
    }
}
