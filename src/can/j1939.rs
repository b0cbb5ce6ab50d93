//! J1939 address claiming (SAE J1939-81), as `run` does it for each
//! source address its outputs carry, on each bus it sends on: the NAME,
//! the network-management frames (Address Claimed, Cannot Claim Address,
//! Request for Address Claimed) and one [`Claimer`] per address and bus,
//! a state machine without I/O that the transmitter drives (README "J1939
//! address claim").
//!
//! The rules kept here:
//! - at start, Address Claimed is sent; an address in 128–247 may carry
//!   other traffic only 250 ms after it (0–127 and 248–253 at once);
//! - a Request for PGN 60928 (to the global address or to ours) is
//!   answered with our claim, or with Cannot Claim Address once the
//!   address is lost;
//! - a contending claim for our address with a lower NAME (higher
//!   priority) takes it: an arbitrary-address-capable node claims the
//!   next free address of its range, others send Cannot Claim Address
//!   (source 254) and stop sending; with a higher NAME we claim again.

/// PGN 59904: Request.
pub const PGN_REQUEST: u32 = 0xEA00;
/// PGN 60928: Address Claimed (and Cannot Claim Address from source 254).
pub const PGN_ADDRESS_CLAIMED: u32 = 0xEE00;
/// The null address: the source of Cannot Claim Address.
pub const NULL_ADDRESS: u8 = 254;
/// The global (broadcast) destination.
pub const GLOBAL: u8 = 255;
/// How long a claimed address in 128–247 stays silent after its claim (µs).
pub const CLAIM_WAIT_US: u64 = 250_000;

/// The 64-bit J1939 NAME; a lower value wins a contended address.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Name(pub u64);

/// The NAME's fields (J1939-81 §4.1.1), each checked against its width.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NameFields {
    pub arbitrary_address_capable: bool,
    /// 3 bits.
    pub industry_group: u8,
    /// 4 bits.
    pub vehicle_system_instance: u8,
    /// 7 bits.
    pub vehicle_system: u8,
    pub function: u8,
    /// 5 bits.
    pub function_instance: u8,
    /// 3 bits.
    pub ecu_instance: u8,
    /// 11 bits.
    pub manufacturer_code: u16,
    /// 21 bits.
    pub identity_number: u32,
}

impl NameFields {
    /// The field that does not fit its width, if one does not.
    pub fn check(&self) -> Result<(), String> {
        let widths: [(&str, u64, u32); 7] = [
            ("industry_group", u64::from(self.industry_group), 3),
            ("vehicle_system_instance", u64::from(self.vehicle_system_instance), 4),
            ("vehicle_system", u64::from(self.vehicle_system), 7),
            ("function_instance", u64::from(self.function_instance), 5),
            ("ecu_instance", u64::from(self.ecu_instance), 3),
            ("manufacturer_code", u64::from(self.manufacturer_code), 11),
            ("identity_number", u64::from(self.identity_number), 21),
        ];
        for (key, value, bits) in widths {
            if value >= 1 << bits {
                return Err(format!(
                    "{key} = {value} does not fit its {bits} bits (at most {})",
                    (1u64 << bits) - 1
                ));
            }
        }
        Ok(())
    }

    /// The NAME: identity number in bits 0–20, manufacturer code 21–31,
    /// ECU instance 32–34, function instance 35–39, function 40–47, a
    /// reserved bit 48, vehicle system 49–55, vehicle system instance
    /// 56–59, industry group 60–62, arbitrary address capable 63.
    pub fn name(&self) -> Name {
        Name(
            u64::from(self.identity_number & 0x1F_FFFF)
                | u64::from(self.manufacturer_code & 0x7FF) << 21
                | u64::from(self.ecu_instance & 0x7) << 32
                | u64::from(self.function_instance & 0x1F) << 35
                | u64::from(self.function) << 40
                | u64::from(self.vehicle_system & 0x7F) << 49
                | u64::from(self.vehicle_system_instance & 0xF) << 56
                | u64::from(self.industry_group & 0x7) << 60
                | u64::from(self.arbitrary_address_capable) << 63,
        )
    }
}

impl Name {
    pub fn arbitrary_address_capable(self) -> bool {
        self.0 >> 63 == 1
    }
}

/// A network-management frame: a 29-bit ID and 8 (or 3) data bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NmFrame {
    pub id: u32,
    pub len: u8,
    pub data: [u8; 8],
}

impl NmFrame {
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// Address Claimed from `source` (Cannot Claim Address when 254), to the
/// global address, priority 6.
pub fn address_claimed(source: u8, name: Name) -> NmFrame {
    NmFrame { id: 0x18EE_FF00 | u32::from(source), len: 8, data: name.0.to_le_bytes() }
}

/// A Request for Address Claimed from `source` to `destination`.
pub fn request_address_claimed(source: u8, destination: u8) -> NmFrame {
    let mut data = [0u8; 8];
    data[..3].copy_from_slice(&PGN_ADDRESS_CLAIMED.to_le_bytes()[..3]);
    NmFrame { id: 0x18EA_0000 | u32::from(destination) << 8 | u32::from(source), len: 3, data }
}

/// A received network-management message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Nm {
    /// Address Claimed (or, from 254, Cannot Claim Address).
    Claimed { source: u8, name: Name },
    /// A Request for PGN `pgn` to `destination`.
    Request { source: u8, destination: u8, pgn: u32 },
}

/// Reads a 29-bit frame as a network-management message, if it is one.
pub fn parse(id: u32, data: &[u8]) -> Option<Nm> {
    let pf = (id >> 16) & 0xFF;
    let ps = ((id >> 8) & 0xFF) as u8;
    let source = (id & 0xFF) as u8;
    // Data page and extended data page must be 0 for these PGNs.
    if (id >> 24) & 0x3 != 0 {
        return None;
    }
    match pf {
        0xEE if data.len() == 8 => {
            let name = Name(u64::from_le_bytes(data.try_into().ok()?));
            Some(Nm::Claimed { source, name })
        }
        0xEA if data.len() >= 3 => {
            let pgn = u32::from(data[0]) | u32::from(data[1]) << 8 | u32::from(data[2]) << 16;
            Some(Nm::Request { source, destination: ps, pgn })
        }
        _ => None,
    }
}

/// The kernel filters (ID, mask; both 29-bit, without the EFF flag) that
/// pass Request and Address Claimed frames to any destination.
pub fn nm_filters() -> [(u32, u32); 2] {
    [(PGN_REQUEST << 8, 0x03FF_0000), (PGN_ADDRESS_CLAIMED << 8, 0x03FF_0000)]
}

/// Where a claim stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClaimState {
    /// Claimed at `since_us`; silent until [`CLAIM_WAIT_US`] later when
    /// the address is in 128–247.
    Claimed { address: u8, since_us: u64 },
    /// No address: Cannot Claim Address was sent; nothing is transmitted.
    Lost,
}

/// What the claimer tells its bus to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// Our address moved (arbitrary-address-capable, after losing it).
    Moved { from: u8, to: u8, by: Name },
    /// We lost our address and have none: Cannot Claim Address was sent.
    Lost { address: u8, by: Name },
}

/// One NAME's claim of one address on one bus.
#[derive(Clone, Debug)]
pub struct Claimer {
    pub name: Name,
    /// The address the configuration gives it (its outputs' source address).
    pub configured: u8,
    pub state: ClaimState,
    /// For an arbitrary-address-capable NAME: the addresses it may move to.
    range: (u8, u8),
    /// Addresses other NAMEs claimed on this bus, seen so far.
    taken: [bool; 256],
    /// A claim that has not gone out yet (the kernel refused it: the
    /// interface down, its queue full): nothing is sent from the address
    /// until it has, and it is retried every period.
    unsent: Option<NmFrame>,
}

impl Claimer {
    /// Starts claiming `address` at `now_us`; its claim is
    /// [`Claimer::pending_claim`] until [`Claimer::claim_sent`].
    pub fn start(name: Name, address: u8, range: (u8, u8), now_us: u64) -> Claimer {
        Claimer {
            name,
            configured: address,
            state: ClaimState::Claimed { address, since_us: now_us },
            range,
            taken: [false; 256],
            unsent: Some(address_claimed(address, name)),
        }
    }

    /// The bus came back (reopened): claim the address held again, with
    /// its wait; a lost address stays lost (the node that took it still
    /// has it).
    pub fn reclaim(&mut self) {
        if let Some(address) = self.address() {
            self.unsent = Some(address_claimed(address, self.name));
        }
    }

    /// The claim still to send, if any.
    pub fn pending_claim(&self) -> Option<NmFrame> {
        self.unsent
    }

    /// The pending claim went out at `now_us`: the 250 ms wait runs from
    /// here, so that a transmitter delayed between deciding and sending
    /// cannot shorten it on the wire.
    pub fn claim_sent(&mut self, now_us: u64) {
        self.unsent = None;
        if let ClaimState::Claimed { address, since_us } = self.state {
            self.state = ClaimState::Claimed { address, since_us: since_us.max(now_us) };
        }
    }

    /// The address to send with at `now_us`, if it may send now.
    pub fn sending_address(&self, now_us: u64) -> Option<u8> {
        if self.unsent.is_some() {
            return None;
        }
        match self.state {
            ClaimState::Claimed { address, since_us } => {
                let wait = (128..=247).contains(&address) && now_us < since_us + CLAIM_WAIT_US;
                (!wait).then_some(address)
            }
            ClaimState::Lost => None,
        }
    }

    /// The address it holds (claimed, waiting or not).
    pub fn address(&self) -> Option<u8> {
        match self.state {
            ClaimState::Claimed { address, .. } => Some(address),
            ClaimState::Lost => None,
        }
    }

    /// Takes a received network-management message; returns the frames
    /// to send in answer and what happened to the claim. `usable` says
    /// whether an address may be moved to (the plan's own rules: not one
    /// of our other claims, and no output that an input would take).
    pub fn on_message(
        &mut self,
        nm: Nm,
        now_us: u64,
        usable: &dyn Fn(u8) -> bool,
        send: &mut dyn FnMut(NmFrame),
    ) -> Option<Event> {
        match nm {
            Nm::Request { destination, pgn, .. } if pgn == PGN_ADDRESS_CLAIMED => {
                let ours = self.address();
                if destination == GLOBAL || Some(destination) == ours {
                    send(address_claimed(ours.unwrap_or(NULL_ADDRESS), self.name));
                }
                None
            }
            Nm::Request { .. } => None,
            Nm::Claimed { source, name } => {
                if name == self.name || source == NULL_ADDRESS {
                    // Our own claim (bridged back), or another node's
                    // Cannot Claim: nothing to contend.
                    return None;
                }
                self.taken[usize::from(source)] = true;
                let address = self.address()?;
                if source != address {
                    return None;
                }
                if name > self.name {
                    // We win: claim again, so that the other node sees it.
                    send(address_claimed(address, self.name));
                    return None;
                }
                // A lower NAME takes the address.
                if self.name.arbitrary_address_capable()
                    && let Some(next) = self.free_address(address, usable)
                {
                    self.state = ClaimState::Claimed { address: next, since_us: now_us };
                    self.unsent = Some(address_claimed(next, self.name));
                    return Some(Event::Moved { from: address, to: next, by: name });
                }
                self.state = ClaimState::Lost;
                self.unsent = None;
                send(address_claimed(NULL_ADDRESS, self.name));
                Some(Event::Lost { address, by: name })
            }
        }
    }

    /// The first address of the range after `from` (wrapping) that no one
    /// has claimed and `usable` allows.
    fn free_address(&self, from: u8, usable: &dyn Fn(u8) -> bool) -> Option<u8> {
        let (lo, hi) = self.range;
        if lo > hi {
            return None;
        }
        let n = u16::from(hi - lo) + 1;
        let start = if (lo..=hi).contains(&from) { u16::from(from - lo) + 1 } else { 0 };
        (0..n)
            .map(|k| lo + ((start + k) % n) as u8)
            .find(|&a| a != from && !self.taken[usize::from(a)] && a < NULL_ADDRESS && usable(a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields() -> NameFields {
        NameFields {
            arbitrary_address_capable: false,
            industry_group: 1,
            vehicle_system_instance: 0,
            vehicle_system: 0,
            function: 9,
            function_instance: 0,
            ecu_instance: 0,
            manufacturer_code: 0x123,
            identity_number: 0x1ABCD,
        }
    }

    #[test]
    fn the_name_puts_each_field_in_its_bits() {
        let n = fields().name().0;
        assert_eq!(n & 0x1F_FFFF, 0x1ABCD);
        assert_eq!((n >> 21) & 0x7FF, 0x123);
        assert_eq!((n >> 40) & 0xFF, 9);
        assert_eq!((n >> 60) & 0x7, 1);
        assert_eq!(n >> 63, 0);
        let mut f = fields();
        f.arbitrary_address_capable = true;
        assert!(f.name().arbitrary_address_capable());
        f.ecu_instance = 8;
        assert!(f.check().unwrap_err().contains("ecu_instance = 8"));
    }

    #[test]
    fn frames_round_trip_through_parse() {
        let name = fields().name();
        let f = address_claimed(0x80, name);
        assert_eq!(f.id, 0x18EEFF80);
        assert_eq!(parse(f.id, f.payload()), Some(Nm::Claimed { source: 0x80, name }));
        let r = request_address_claimed(0xF9, 0x80);
        assert_eq!(r.id, 0x18EA80F9);
        assert_eq!(r.payload(), &[0x00, 0xEE, 0x00]);
        assert_eq!(
            parse(r.id, r.payload()),
            Some(Nm::Request { source: 0xF9, destination: 0x80, pgn: 0xEE00 })
        );
        assert_eq!(parse(0x0CFF3080, &[0; 8]), None);
    }

    #[test]
    fn the_claim_waits_250_ms_in_128_to_247_only() {
        let mut c = Claimer::start(fields().name(), 0x80, (128, 247), 1_000_000);
        let claim = c.pending_claim().expect("a claim to send");
        assert_eq!(claim.id & 0xFF, 0x80);
        // Not sent yet (the interface is down, say): nothing goes out.
        assert_eq!(c.sending_address(5_000_000), None);
        c.claim_sent(1_000_000);
        assert_eq!(c.pending_claim(), None);
        assert_eq!(c.sending_address(1_000_000 + 249_999), None);
        assert_eq!(c.sending_address(1_000_000 + 250_000), Some(0x80));
        // Reopened: claimed again, and silent again until it is sent.
        c.reclaim();
        assert_eq!(c.sending_address(2_000_000), None);
        c.claim_sent(2_000_000);
        assert_eq!(c.sending_address(2_250_000), Some(0x80));
        let mut c = Claimer::start(fields().name(), 0x20, (128, 247), 1_000_000);
        c.claim_sent(1_000_000);
        assert_eq!(c.sending_address(1_000_000), Some(0x20));
    }

    #[test]
    fn contention_follows_the_names() {
        let ours = fields().name();
        let any = |_: u8| true;
        let mut c = Claimer::start(ours, 0x80, (128, 247), 0);
        c.claim_sent(0);
        let mut sent = Vec::new();
        // A higher NAME: we claim again and keep the address.
        let higher = Name(ours.0 + 1);
        let e = c.on_message(Nm::Claimed { source: 0x80, name: higher }, 10, &any, &mut |f| sent.push(f));
        assert_eq!((e, sent.len(), c.address()), (None, 1, Some(0x80)));
        assert_eq!(sent[0], address_claimed(0x80, ours));
        // A request to the global address is answered.
        sent.clear();
        c.on_message(
            Nm::Request { source: 1, destination: GLOBAL, pgn: PGN_ADDRESS_CLAIMED },
            20,
            &any,
            &mut |f| sent.push(f),
        );
        assert_eq!(sent, vec![address_claimed(0x80, ours)]);
        // A lower NAME takes it: Cannot Claim, nothing sent after.
        sent.clear();
        let lower = Name(ours.0 - 1);
        let e = c.on_message(Nm::Claimed { source: 0x80, name: lower }, 30, &any, &mut |f| sent.push(f));
        assert_eq!(e, Some(Event::Lost { address: 0x80, by: lower }));
        assert_eq!(sent, vec![address_claimed(NULL_ADDRESS, ours)]);
        assert_eq!(c.sending_address(1_000_000), None);
        c.reclaim();
        assert_eq!(c.pending_claim(), None, "a lost address is not claimed again on reopen");
        // A request is then answered with Cannot Claim.
        sent.clear();
        c.on_message(
            Nm::Request { source: 1, destination: GLOBAL, pgn: PGN_ADDRESS_CLAIMED },
            40,
            &any,
            &mut |f| sent.push(f),
        );
        assert_eq!(sent, vec![address_claimed(NULL_ADDRESS, ours)]);
    }

    #[test]
    fn an_arbitrary_address_capable_name_moves_to_a_free_address() {
        let mut f = fields();
        f.arbitrary_address_capable = true;
        let ours = f.name();
        let mut c = Claimer::start(ours, 0x80, (0x80, 0x83), 0);
        c.claim_sent(0);
        let mut sent = Vec::new();
        let other = Name(1);
        // 0x81 is claimed by someone else; 0x82 is refused by the plan.
        c.on_message(Nm::Claimed { source: 0x81, name: Name(7) }, 0, &|_| true, &mut |f| sent.push(f));
        let usable = |a: u8| a != 0x82;
        let e = c.on_message(Nm::Claimed { source: 0x80, name: other }, 1000, &usable, &mut |f| sent.push(f));
        assert_eq!(e, Some(Event::Moved { from: 0x80, to: 0x83, by: other }));
        assert_eq!(c.pending_claim(), Some(address_claimed(0x83, ours)));
        assert_eq!(c.sending_address(1000 + 250_000), None, "not before its claim is out");
        c.claim_sent(2000);
        assert_eq!(c.sending_address(2000 + 250_000), Some(0x83));
    }
}
