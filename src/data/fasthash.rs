//! A fast hasher for the loader's maps of names (samples, object classes):
//! the multiply-rotate hash of rustc's FxHasher with a finaliser that mixes
//! every bit into the low ones, several times faster than std's SipHash on
//! short keys. Not keyed, so not for maps of names an
//! outsider chooses in a long-lived process; the loader's maps live for one
//! load, and nothing iterates them where their order would reach an output.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// rustc's FxHasher (word at a time).
#[derive(Default, Clone, Copy)]
pub struct FxHasher {
    hash: u64,
}

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl FxHasher {
    #[inline]
    fn add(&mut self, word: u64) {
        self.hash = (self.hash.rotate_left(5) ^ word).wrapping_mul(SEED);
    }
}

impl Hasher for FxHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            self.add(u64::from_le_bytes(c.try_into().expect("8 bytes")));
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mut word = [0u8; 8];
            word[..rest.len()].copy_from_slice(rest);
            self.add(u64::from_le_bytes(word));
        }
    }

    #[inline]
    fn write_u8(&mut self, i: u8) {
        self.add(u64::from(i));
    }

    #[inline]
    fn write_u64(&mut self, i: u64) {
        self.add(i);
    }

    #[inline]
    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }

    /// splitmix64's finaliser: the multiply leaves a word's first bytes
    /// (the common prefix `s0000…` of sample ids) in the low bits a table
    /// indexes by, so every bit is mixed into them.
    #[inline]
    fn finish(&self) -> u64 {
        let mut z = self.hash;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

pub type FastBuild = BuildHasherDefault<FxHasher>;
/// A `HashMap` with [`FxHasher`].
pub type FastMap<K, V> = HashMap<K, V, FastBuild>;
/// A `HashSet` with [`FxHasher`].
pub type FastSet<K> = HashSet<K, FastBuild>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fast_map_finds_what_it_holds() {
        let names: Vec<String> = (0..1000).map(|i| format!("s{i:05}")).collect();
        let map: FastMap<&str, usize> = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.as_str(), i))
            .collect();
        for (i, n) in names.iter().enumerate() {
            assert_eq!(map[n.as_str()], i);
        }
        assert!(!map.contains_key("s01000"));
    }

    /// Sample ids share their first bytes: their hashes must still spread
    /// over a table's low bits (buckets).
    #[test]
    fn ids_with_a_common_prefix_spread_over_buckets() {
        use std::hash::BuildHasher;
        let b = FastBuild::default();
        let buckets: FastSet<u64> = (0..4096)
            .map(|i| b.hash_one(format!("s{i:07}").as_str()) & 4095)
            .collect();
        assert!(buckets.len() > 2000, "{} buckets of 4096", buckets.len());
    }
}
