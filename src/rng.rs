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

    #[test]
    fn uniform_is_deterministic_and_roughly_uniform() {
        assert_eq!(uniform(7, &[1, 2, 3]), uniform(7, &[1, 2, 3]));
        assert_ne!(uniform(7, &[1, 2, 3]), uniform(8, &[1, 2, 3]));
        let n = 20_000;
        let mean: f64 = (0..n).map(|i| uniform(1, &[i])).sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        let var: f64 = (0..n).map(|i| normal(1, &[i]).powi(2)).sum::<f64>() / n as f64;
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }
}
