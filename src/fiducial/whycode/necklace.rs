//! WhyCode identities: the necklace code table (fiducials.md §3).
//!
//! Owns the table that maps an n-bit word read around the ring (starting point unknown) to its
//! canonical code's index and the rotation that leads there, and the inverse (ID -> code word)
//! that the pad drawing needs. Refuses widths the table cannot hold (n outside 2..=16): the table
//! has 2^n entries and is built once, at construction, never per frame.

use thiserror::Error;

/// Smallest supported code width, bits.
pub const MIN_BITS: u32 = 2;
/// Largest supported code width, bits (the table has 2^n entries).
pub const MAX_BITS: u32 = 16;

/// Why a necklace table cannot be built or an ID has no code.
#[derive(Debug, Error, PartialEq)]
pub enum NecklaceError {
    /// The code width is outside what the table supports.
    #[error("necklace code width {bits} bits is outside {MIN_BITS}..={MAX_BITS}")]
    Bits {
        /// The requested width, bits.
        bits: u32,
    },
    /// The minimum Hamming distance must be at least 1.
    #[error("necklace minimum Hamming distance {hamming} must be at least 1")]
    Hamming {
        /// The requested distance.
        hamming: u32,
    },
    /// The ID is not in the table (IDs are 1-based).
    #[error("WhyCode ID {id} does not exist for {bits} bits (valid: 1..={count})")]
    UnknownId {
        /// The requested ID.
        id: u32,
        /// The code width, bits.
        bits: u32,
        /// How many IDs the table has.
        count: u32,
    },
}

/// What a word read around the ring decodes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoded {
    /// The marker ID (1-based); 0 when the word is not a valid code.
    pub id: u32,
    /// Right-rotations from the observed word to its canonical code (0..n).
    pub rotation: u32,
}

/// The necklace table for n bits and minimum Hamming distance h.
#[derive(Debug, Clone)]
pub struct Necklace {
    bits: u32,
    /// Per word: (canonical index, rotation), or `None` for unknown words.
    table: Vec<Option<(u32, u32)>>,
    /// Canonical code words, by index (ID − 1).
    codes: Vec<u32>,
}

impl Necklace {
    /// Builds the table by the algorithm of fiducials.md §3.
    ///
    /// # Errors
    /// When `bits` is outside [`MIN_BITS`]..=[`MAX_BITS`] or `hamming` is 0.
    pub fn new(bits: u32, hamming: u32) -> Result<Self, NecklaceError> {
        if !(MIN_BITS..=MAX_BITS).contains(&bits) {
            return Err(NecklaceError::Bits { bits });
        }
        if hamming == 0 {
            return Err(NecklaceError::Hamming { hamming });
        }
        let size = 1usize << bits;
        let mut table: Vec<Option<(u32, u32)>> = vec![None; size];
        let mut codes: Vec<u32> = Vec::new();
        let top = 1u32 << (bits - 1);
        for word in 1..size as u32 {
            // The n right-rotations of the word; periodic words repeat early.
            let mut cur = word;
            let mut periodic = false;
            let mut min_ham = u32::MAX;
            let mut hit: Option<(u32, u32)> = None;
            for r in 0..bits {
                if r > 0 {
                    cur = cur / 2 + (cur % 2) * top;
                    if cur == word {
                        periodic = true;
                    }
                }
                for (index, &code) in codes.iter().enumerate() {
                    let ham = (cur ^ code).count_ones();
                    if ham < min_ham {
                        min_ham = ham;
                    }
                    if ham == 0 && hit.is_none() {
                        hit = Some((index as u32, r));
                    }
                }
            }
            if min_ham == 0 {
                table[word as usize] = hit;
            } else if min_ham >= hamming && !periodic {
                table[word as usize] = Some((codes.len() as u32, 0));
                codes.push(word);
            }
        }
        Ok(Necklace { bits, table, codes })
    }

    /// The code width, bits.
    pub fn bits(&self) -> u32 {
        self.bits
    }

    /// How many valid IDs the table has (IDs are 1..=count).
    pub fn count(&self) -> u32 {
        self.codes.len() as u32
    }

    /// The canonical code word of marker `id` (1-based), n bits, MSB first.
    ///
    /// # Errors
    /// When `id` is 0 or larger than [`Necklace::count`].
    pub fn code(&self, id: u32) -> Result<u32, NecklaceError> {
        id.checked_sub(1)
            .and_then(|i| self.codes.get(i as usize).copied())
            .ok_or(NecklaceError::UnknownId {
                id,
                bits: self.bits,
                count: self.count(),
            })
    }

    /// Decodes an observed word (n bits, MSB first); unknown words give ID 0.
    pub fn decode(&self, word: u32) -> Decoded {
        match self.table.get(word as usize).copied().flatten() {
            Some((index, rotation)) => Decoded {
                id: index + 1,
                rotation,
            },
            None => Decoded { id: 0, rotation: 0 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(bits: u32) -> Vec<String> {
        let t = Necklace::new(bits, 1).expect("valid width");
        (1..=t.count())
            .map(|id| format!("{:0w$b}", t.code(id).expect("in range"), w = bits as usize))
            .collect()
    }

    #[test]
    fn counts_match_the_spec_table() {
        let expected: &[(u32, u32, u32)] = &[
            (3, 1, 2),
            (4, 1, 3),
            (5, 1, 6),
            (5, 2, 3),
            (5, 3, 2),
            (6, 1, 9),
            (7, 1, 18),
            (8, 1, 30),
            (8, 2, 16),
            (8, 3, 3),
            (9, 1, 56),
            (10, 1, 99),
            (10, 2, 51),
            (10, 3, 7),
            (11, 1, 186),
            (12, 1, 335),
        ];
        for &(bits, h, count) in expected {
            let t = Necklace::new(bits, h).expect("valid width");
            assert_eq!(t.count(), count, "bits {bits}, h {h}");
        }
    }

    #[test]
    fn five_six_and_eight_bit_lists() {
        assert_eq!(
            list(5),
            ["00001", "00011", "00101", "00111", "01011", "01111"]
        );
        assert_eq!(
            list(6),
            [
                "000001", "000011", "000101", "000111", "001011", "001101", "001111", "010111",
                "011111"
            ]
        );
        let eight = "00000001 00000011 00000101 00000111 00001001 00001011 00001101 00001111 \
                     00010011 00010101 00010111 00011001 00011011 00011101 00011111 00100101 \
                     00100111 00101011 00101101 00101111 00110101 00110111 00111011 00111101 \
                     00111111 01010111 01011011 01011111 01101111 01111111";
        assert_eq!(list(8), eight.split_whitespace().collect::<Vec<_>>());
    }

    #[test]
    fn every_rotation_decodes_to_its_canonical_code() {
        let t = Necklace::new(8, 1).expect("valid width");
        for id in 1..=t.count() {
            let code = t.code(id).expect("in range");
            // Left-rotate the canonical code by k: k right-rotations bring it back.
            for k in 0..8 {
                let word = ((code << k) | (code >> (8 - k))) & 0xff;
                let d = t.decode(word);
                assert_eq!(d.id, id, "word {word:08b}");
                assert_eq!(d.rotation, k % 8, "word {word:08b}");
            }
        }
    }

    #[test]
    fn unknown_words_and_bad_ids() {
        let t = Necklace::new(8, 1).expect("valid width");
        assert_eq!(t.decode(0).id, 0);
        assert_eq!(t.decode(0xff).id, 0, "periodic all-ones word");
        assert_eq!(t.decode(0b0101_0101).id, 0, "periodic word");
        assert_eq!(t.decode(0x1ff).id, 0, "wider than the table");
        assert!(t.code(0).is_err());
        assert!(t.code(31).is_err());
        assert_eq!(
            Necklace::new(1, 1).err(),
            Some(NecklaceError::Bits { bits: 1 })
        );
        assert_eq!(
            Necklace::new(8, 0).err(),
            Some(NecklaceError::Hamming { hamming: 0 })
        );
    }
}
