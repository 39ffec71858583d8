//! The CRC32 of `LowCmd_` / `LowState_`.
//!
//! Unitree's `crc32_core` (unitree_sdk2 `example/go2/go2_low_level.cpp`) runs the polynomial
//! 0x04C11DB7 bit by bit, MSB first, from 0xFFFFFFFF with no reflection and no final XOR, over the
//! struct read as little-endian 32-bit words. That is CRC-32/MPEG-2 over the bytes of each word
//! taken most significant first, which is what [`crc32_words`] computes with a byte table.

/// CRC-32/MPEG-2 table for polynomial 0x04C11DB7 (MSB first).
const TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u32) << 24;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000_0000 != 0 {
                (crc << 1) ^ 0x04C1_1DB7
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// CRC-32/MPEG-2 of `bytes` in order (init 0xFFFFFFFF, no reflection, no final XOR).
pub fn crc32_mpeg2(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0xFFFF_FFFF, |crc, &b| {
        (crc << 8) ^ TABLE[(((crc >> 24) as u8) ^ b) as usize]
    })
}

/// Unitree's CRC over `bytes` read as little-endian u32 words (a trailing partial word is
/// ignored, as `crc32_core` only sees whole words).
pub fn crc32_words(bytes: &[u8]) -> u32 {
    bytes.chunks_exact(4).fold(0xFFFF_FFFF, |mut crc, word| {
        for &b in word.iter().rev() {
            crc = (crc << 8) ^ TABLE[(((crc >> 24) as u8) ^ b) as usize];
        }
        crc
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bit-by-bit loop of `crc32_core`, as Unitree writes it.
    fn crc32_core(words: &[u32]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &data in words {
            let mut xbit = 1u32 << 31;
            for _ in 0..32 {
                crc = if crc & 0x8000_0000 != 0 {
                    (crc << 1) ^ 0x04C1_1DB7
                } else {
                    crc << 1
                };
                if data & xbit != 0 {
                    crc ^= 0x04C1_1DB7;
                }
                xbit >>= 1;
            }
        }
        crc
    }

    #[test]
    fn mpeg2_check_value() {
        assert_eq!(crc32_mpeg2(b"123456789"), 0x0376_E6E7);
    }

    #[test]
    fn the_table_form_equals_the_bitwise_loop() {
        let mut x = 0x1234_5678u32;
        for len in [0usize, 1, 7, 202, 294] {
            let words: Vec<u32> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x
                })
                .collect();
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            assert_eq!(crc32_words(&bytes), crc32_core(&words), "{len} words");
        }
    }
}
