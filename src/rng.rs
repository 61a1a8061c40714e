//! Counter-based randomness: every random number is a pure function of (seed, keys), so results
//! do not depend on thread count, chunking, iteration order or backend.

/// SplitMix64's finaliser: a bijective 64-bit mixer with good avalanche.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A 64-bit hash of a seed and a key path.
#[inline]
pub fn hash(seed: u64, keys: &[u64]) -> u64 {
    let mut h = mix(seed ^ 0x9e37_79b9_7f4a_7c15);
    for &k in keys {
        h = mix(h ^ mix(k.wrapping_add(0x632b_e59b_d9b4_e019)));
    }
    h
}

/// Uniform in [0, 1).
#[inline]
pub fn uniform(seed: u64, keys: &[u64]) -> f64 {
    (hash(seed, keys) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Standard normal (Box-Muller on two counter-derived uniforms).
pub fn normal(seed: u64, keys: &[u64]) -> f64 {
    let h = hash(seed, keys);
    let u1 = ((h >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
    let u2 = (mix(h) >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A stream of numbers under one key path, for code that draws a few values in sequence.
pub struct Stream {
    seed: u64,
    key: u64,
    counter: u64,
}

impl Stream {
    pub fn new(seed: u64, keys: &[u64]) -> Stream {
        Stream { seed, key: hash(seed, keys), counter: 0 }
    }
    pub fn uniform(&mut self) -> f64 {
        self.counter += 1;
        uniform(self.seed, &[self.key, self.counter])
    }
    pub fn normal(&mut self) -> f64 {
        self.counter += 1;
        normal(self.seed, &[self.key, self.counter])
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mixer is SplitMix64's: with no keys, seed 0 hashes to that generator's published
    /// first output for seed 0 (so every run, machine and build draws the same numbers).
    #[test]
    fn the_mixer_is_splitmix64() {
        assert_eq!(hash(0, &[]), 0xe220_a839_7b1d_cdaf);
    }

    /// Every key of the path, its order and the seed change the number, and distinct key paths
    /// do not collide.
    #[test]
    fn every_key_counts() {
        assert_ne!(hash(7, &[1, 2]), hash(7, &[2, 1]));
        assert_ne!(hash(7, &[1]), hash(7, &[1, 0]));
        assert_ne!(hash(7, &[1, 2, 3]), hash(8, &[1, 2, 3]));
        let mut all: Vec<u64> = (0..100u64).flat_map(|a| (0..200u64).map(move |b| hash(3, &[a, b]))).collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 20_000);
    }

    #[test]
    fn uniform_and_normal_have_their_moments() {
        let n = 20_000;
        let u: Vec<f64> = (0..n).map(|i| uniform(1, &[i])).collect();
        assert!(u.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = u.iter().sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        let below_tenth = u.iter().filter(|&&x| x < 0.1).count() as f64 / n as f64;
        assert!((below_tenth - 0.1).abs() < 0.01, "{below_tenth}");
        let z: Vec<f64> = (0..n).map(|i| normal(1, &[i])).collect();
        let (zm, var) = (z.iter().sum::<f64>() / n as f64, z.iter().map(|x| x * x).sum::<f64>() / n as f64);
        assert!(zm.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {zm}, variance {var}");
    }

    /// A stream's k-th number does not depend on what else was drawn before it elsewhere: two
    /// streams under different keys interleaved give what each gives alone.
    #[test]
    fn streams_are_independent_of_interleaving() {
        let mut s = Stream::new(5, &[1]);
        let alone: Vec<f64> = (0..50).map(|_| s.uniform()).collect();
        let (mut a, mut b) = (Stream::new(5, &[1]), Stream::new(5, &[2]));
        let mixed: Vec<f64> = (0..50)
            .map(|_| {
                b.normal();
                a.uniform()
            })
            .collect();
        assert_eq!(alone, mixed);
        assert_ne!(alone[0], Stream::new(5, &[2]).uniform());
    }
}
