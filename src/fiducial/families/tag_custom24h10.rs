//! The tagCustom24h10 family as data (fiducials.md §8.3): 7x7 cells, a reversed border, 24 data
//! cells in the outer ring and the centre cell free for a nested tag; 18 codes, minimum Hamming
//! distance 10 with rotations.

use super::FamilyTable;

/// tagCustom24h10, the 18-code version with the black border outside (fiducials.md §8.3).
pub const TAG_CUSTOM_24H10: FamilyTable = FamilyTable {
    name: "tagCustom24h10",
    nbits: 24,
    h: 10,
    width_at_border: 3,
    total_width: 7,
    reversed_border: true,
    bit_x: &[
        -2, -1, 0, 1, 2, 3, 4, 4, 4, 4, 4, 4, 4, 3, 2, 1, 0, -1, -2, -2, -2, -2, -2, -2,
    ],
    bit_y: &[
        -2, -2, -2, -2, -2, -2, -2, -1, 0, 1, 2, 3, 4, 4, 4, 4, 4, 4, 4, 3, 2, 1, 0, -1,
    ],
    codes: &[
        0x35f18b, 0xe302da, 0xae1fb3, 0x5b3102, 0xeef308, 0xdf4f58, 0xe5476f, 0x1719a5, 0xe93754,
        0xa91928, 0x6534e2, 0xba0b46, 0xd91f8f, 0x76195b, 0xa06d5a, 0x33c932, 0x287abe, 0x60bb23,
    ],
};
