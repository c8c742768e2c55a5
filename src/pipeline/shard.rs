//! `--shard i/N`: a deterministic split of a dataset's images over N workers. Image
//! `(scene_id, im_id)` belongs to shard `h(scene_id, im_id) mod N` with a fixed integer hash,
//! so every worker decides alone, from the image ids only, and the shards are disjoint and
//! cover every image whatever files or order each worker sees.

use std::str::FromStr;

/// Shard `index` of `count` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// Whether image `(scene_id, im_id)` belongs to this shard.
    pub fn contains(&self, scene_id: u32, im_id: u32) -> bool {
        shard_of(scene_id, im_id, self.count) == self.index
    }
}

/// The shard of an image among `count` (SplitMix64 finalizer of the packed ids).
pub fn shard_of(scene_id: u32, im_id: u32, count: u32) -> u32 {
    let mut z = ((scene_id as u64) << 32 | im_id as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z % count.max(1) as u64) as u32
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?}: expected i/N, e.g. 0/4"))?;
        let index: u32 = i
            .trim()
            .parse()
            .map_err(|_| format!("{s:?}: i is not a number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("{s:?}: N is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("{s:?}: need 0 <= i < N"));
        }
        Ok(Shard { index, count })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_images_and_parse() {
        let shards: Vec<Shard> = (0..3).map(|i| format!("{i}/3").parse().unwrap()).collect();
        let mut sizes = [0; 3];
        for scene in 1..5 {
            for im in 0..50 {
                let owners: Vec<usize> =
                    (0..3).filter(|&k| shards[k].contains(scene, im)).collect();
                assert_eq!(owners.len(), 1);
                sizes[owners[0]] += 1;
            }
        }
        assert!(sizes.iter().all(|&s| s > 40), "{sizes:?}");
        assert!("3/3".parse::<Shard>().is_err());
        assert!("1-3".parse::<Shard>().is_err());
    }
}
