//! The CRC that guards every A1 low-level UDP packet (unitree_legged_sdk v3.2–3.3.4,
//! `shared/facts/unitree_a1_lowlevel_udp.md` §7).
//!
//! Polynomial 0x04C11DB7, initial value 0xFFFFFFFF, no reflection, no final XOR. The
//! input is a sequence of 32-bit words read little-endian from the packet, each
//! shifted in most-significant bit first. For a packet of N bytes the SDK covers
//! ⌊N/4⌋ − 1 words and stores the result little-endian in the last 4 bytes.
//! This equals CRC-32/MPEG-2 over the packet bytes with the byte order reversed inside
//! every 4-byte group (proven in the tests).
//!
//! [`crc32_words_bitwise`] is a literal transcription of the SDK's `crc32_core` and
//! serves as the reference; [`crc32_words`] is a table-driven (slice-by-4) fast path
//! that is proven equal to it by a property test.

/// The CRC polynomial (normal form).
pub const POLY: u32 = 0x04C1_1DB7;
/// The initial register value.
pub const INIT: u32 = 0xFFFF_FFFF;

/// Read the little-endian word at word index `i` of `data` (caller guarantees bounds).
#[inline(always)]
fn word_le(data: &[u8], i: usize) -> u32 {
    let o = 4 * i;
    u32::from_le_bytes([data[o], data[o + 1], data[o + 2], data[o + 3]])
}

/// Bitwise reference: CRC over the first ⌊len/4⌋ little-endian words of `data`
/// (trailing bytes that do not fill a word are ignored), exactly as the SDK's
/// `crc32_core(uint32_t* ptr, uint32_t len)` does.
pub fn crc32_words_bitwise(data: &[u8]) -> u32 {
    let mut crc = INIT;
    for i in 0..data.len() / 4 {
        let word = word_le(data, i);
        let mut xbit: u32 = 1 << 31;
        for _ in 0..32 {
            if crc & 0x8000_0000 != 0 {
                crc = (crc << 1) ^ POLY;
            } else {
                crc <<= 1;
            }
            if word & xbit != 0 {
                crc ^= POLY;
            }
            xbit >>= 1;
        }
    }
    crc
}

/// Slice-by-4 tables: `TABLES[k][b]` is the register after shifting byte `b`, placed at
/// bits 8k..8k+7 of an otherwise zero register, through 32 zero-bit steps.
static TABLES: [[u32; 256]; 4] = make_tables();

const fn make_tables() -> [[u32; 256]; 4] {
    let mut t = [[0u32; 256]; 4];
    let mut b = 0;
    while b < 256 {
        let mut r = (b as u32) << 24;
        let mut k = 0;
        while k < 8 {
            r = if r & 0x8000_0000 != 0 {
                (r << 1) ^ POLY
            } else {
                r << 1
            };
            k += 1;
        }
        t[0][b] = r;
        b += 1;
    }
    let mut n = 1;
    while n < 4 {
        let mut b = 0;
        while b < 256 {
            let prev = t[n - 1][b];
            t[n][b] = (prev << 8) ^ t[0][(prev >> 24) as usize];
            b += 1;
        }
        n += 1;
    }
    t
}

/// Table-driven CRC over the first ⌊len/4⌋ little-endian words of `data`; same result
/// as [`crc32_words_bitwise`].
///
/// Because the register is as wide as a word, shifting a word in MSB-first equals
/// XOR-ing it into the register and then shifting 32 zero bits, which the four tables
/// do one byte lane each.
pub fn crc32_words(data: &[u8]) -> u32 {
    let mut crc = INIT;
    for chunk in data.chunks_exact(4) {
        let x = crc ^ u32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        crc = TABLES[3][(x >> 24) as usize]
            ^ TABLES[2][((x >> 16) & 0xFF) as usize]
            ^ TABLES[1][((x >> 8) & 0xFF) as usize]
            ^ TABLES[0][(x & 0xFF) as usize];
    }
    crc
}

/// Number of bytes the SDK's CRC covers in a packet of `len` bytes: (⌊len/4⌋ − 1)·4
/// (0 for packets shorter than 8 bytes).
pub const fn covered_len(len: usize) -> usize {
    (len / 4).saturating_sub(1) * 4
}

/// The CRC the SDK computes for a whole wire packet `packet` (covers ⌊N/4⌋ − 1 words).
pub fn packet_crc(packet: &[u8]) -> u32 {
    let n = covered_len(packet.len()).min(packet.len());
    crc32_words(&packet[..n])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Textbook CRC-32/MPEG-2 (byte-wise, MSB first), for the equivalence check only.
    fn mpeg2(data: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &byte in data {
            crc ^= (byte as u32) << 24;
            for _ in 0..8 {
                crc = if crc & 0x8000_0000 != 0 {
                    (crc << 1) ^ 0x04C1_1DB7
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    fn swap_words(data: &[u8]) -> Vec<u8> {
        data.chunks_exact(4)
            .flat_map(|c| [c[3], c[2], c[1], c[0]])
            .collect()
    }

    #[test]
    fn mpeg2_reference_check_value() {
        assert_eq!(mpeg2(b"123456789"), 0x0376_E6E7);
    }

    #[test]
    fn single_word_vectors() {
        for f in [crc32_words_bitwise, crc32_words] {
            assert_eq!(f(&0u32.to_le_bytes()), 0xC704_DD7B);
            assert_eq!(f(&0x1234_5678u32.to_le_bytes()), 0xDF8A_8A2B);
        }
    }

    #[test]
    fn empty_input_is_init() {
        assert_eq!(crc32_words_bitwise(&[]), INIT);
        assert_eq!(crc32_words(&[1, 2, 3]), INIT);
        assert_eq!(packet_crc(&[]), INIT);
        assert_eq!(packet_crc(&[9; 7]), INIT);
    }

    #[test]
    fn covered_lengths_match_sheet() {
        assert_eq!(covered_len(610), 604);
        assert_eq!(covered_len(771), 764);
    }

    #[test]
    fn low_cmd_with_only_level_flag() {
        let mut p = [0u8; 610];
        p[0] = 0xFF;
        assert_eq!(crc32_words_bitwise(&p[..604]), 0xA481_9405);
        assert_eq!(packet_crc(&p), 0xA481_9405);
    }

    #[test]
    fn init_cmd_data_packet_built_by_hand() {
        // Independent of the wire encoder: lay out InitCmdData bytes from the sheet.
        let mut p = [0u8; 610];
        p[0] = 0xFF;
        for i in 0..20 {
            let r = 10 + 27 * i;
            p[r] = 0x0A;
            p[r + 1..r + 5].copy_from_slice(&[0xB9, 0xD2, 0xFF, 0x4E]);
            p[r + 5..r + 9].copy_from_slice(&[0x00, 0x00, 0x7A, 0x46]);
        }
        assert_eq!(crc32_words_bitwise(&p[..604]), 0x1359_692F);
        assert_eq!(packet_crc(&p).to_le_bytes(), [0x2F, 0x69, 0x59, 0x13]);
    }

    #[test]
    fn equals_mpeg2_over_swapped_words_on_vectors() {
        let mut p = [0u8; 610];
        p[0] = 0xFF;
        assert_eq!(mpeg2(&swap_words(&p[..604])), 0xA481_9405);
        assert_eq!(
            mpeg2(&swap_words(&0x1234_5678u32.to_le_bytes())),
            0xDF8A_8A2B
        );
    }

    proptest! {
        #[test]
        fn table_equals_bitwise(data in proptest::collection::vec(any::<u8>(), 0..800)) {
            prop_assert_eq!(crc32_words(&data), crc32_words_bitwise(&data));
        }

        #[test]
        fn bitwise_equals_mpeg2_over_swapped_words(
            data in proptest::collection::vec(any::<u8>(), 0..800)
        ) {
            prop_assert_eq!(crc32_words_bitwise(&data), mpeg2(&swap_words(&data)));
        }
    }
}
