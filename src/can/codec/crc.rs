//! CRC-8 SAE J1850, the checksum of an input frame: over a whole slice
//! ([`crc8_j1850`]) or over a frame but its checksum byte
//! ([`crc8_j1850_without`]).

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_j1850_check_value() {
        assert_eq!(crc8_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_j1850(&[]), 0x00);
    }
}
