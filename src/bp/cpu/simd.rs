//! Eight f32 lanes for the M^3 kernels, written once against the `F8` trait and compiled twice:
//! `Lanes` (plain arrays, any CPU) and, on x86-64 with AVX2 and FMA, `Avx2` (one register).
//! Every operation is the same IEEE operation in both, lane by lane, and the exps and
//! `ln` are `fastmath`'s operation for operation, so both give the scalar code's bits; the
//! intrinsics exist because the autovectoriser leaves parts of these loops scalar (2-3x).
//!
//! Everything between `run_avx2` and the intrinsics must inline into it, or the intrinsics
//! become calls from code compiled without AVX2 (4x slower, silently): generic helpers are
//! `#[inline(always)]`, and closures carry only loads and adds (an exp in a closure is not
//! inlined; see `Exp`). `perf report` of `posefuse bench --instance` shows it: no
//! `core_arch` symbol may appear.

use crate::fastmath::{self as fm, EXP_MIN_ARG};

/// A kernel body generic over its lanes, for `dispatch`.
pub(crate) trait Kernel {
    type Out;
    fn run<V: F8>(self) -> Self::Out;
}

/// Whether this CPU runs the `Avx2` lanes.
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Whether a test of the AVX2 kernels can run here: on a CPU without AVX2 and FMA it says so
/// and the test passes on the portable lanes alone, unless `POSEFUSE_REQUIRE_AVX2=1` (as
/// `.ci/run` sets), which makes that a failure, so that the AVX2 kernels cannot go untested.
#[cfg(test)]
pub(crate) fn avx2_for_test() -> bool {
    if has_avx2() {
        return true;
    }
    assert!(std::env::var("POSEFUSE_REQUIRE_AVX2").ok().is_none_or(|v| v != "1"), "POSEFUSE_REQUIRE_AVX2=1 but this CPU has no AVX2+FMA: the AVX2 kernels are not tested");
    eprintln!("no AVX2+FMA on this CPU: the portable lanes are the only ones used");
    false
}

/// Runs `k` with the `Avx2` lanes where the CPU has them, else with the portable ones: the
/// same bits either way.
#[inline(always)]
pub(crate) fn dispatch<K: Kernel>(k: K) -> K::Out {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked).
        return unsafe { run_avx2(k) };
    }
    k.run::<Lanes>()
}

/// `k.run::<Avx2>()`, compiled with AVX2 and FMA so that the lanes' intrinsics inline.
///
/// # Safety
/// The CPU must have AVX2 and FMA (`has_avx2`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn run_avx2<K: Kernel>(k: K) -> K::Out {
    k.run::<Avx2>()
}

pub(crate) trait F8: Copy {
    fn splat(x: f32) -> Self;
    /// The first 8 values of `s`.
    fn load(s: &[f32]) -> Self;
    fn store(self, s: &mut [f32]);
    fn array(self) -> [f32; 8];
    fn add(self, b: Self) -> Self;
    fn sub(self, b: Self) -> Self;
    fn mul(self, b: Self) -> Self;
    /// self * b + c, rounded once.
    fn mul_add(self, b: Self, c: Self) -> Self;
    /// c - self * b, rounded once: `(-self).mul_add(b, c)`.
    fn neg_mul_add(self, b: Self, c: Self) -> Self;
    /// `if self > b { self } else { b }` per lane.
    fn max(self, b: Self) -> Self;
    /// `if self < b { self } else { b }` per lane.
    fn min(self, b: Self) -> Self;
    fn sqrt(self) -> Self;
    /// `-self` (the sign bit flipped) and `self.abs()`.
    fn neg(self) -> Self;
    fn abs(self) -> Self;
    /// `if self == b { x } else { y }` per lane.
    fn select_eq(self, b: Self, x: Self, y: Self) -> Self;
    /// `fastmath::exp`, `fastmath::exp_fused`, `fastmath::exp2_nonpositive` and `fastmath::ln`
    /// per lane.
    fn exp(self) -> Self;
    fn exp_fused(self) -> Self;
    fn exp2_nonpositive(self) -> Self;
    fn ln(self) -> Self;

    /// `fastmath`'s lane sum ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)).
    #[inline(always)]
    fn lane_sum(self) -> f32 {
        super::lanes(self.array())
    }
    /// Largest lane (exact in any order).
    #[inline(always)]
    fn lane_max(self) -> f32 {
        self.array().iter().fold(-3.0e38f32, |a, &b| if b > a { b } else { a })
    }
}

/// `lanes` lane by lane: eight sums of eight accumulators each, in the shaders' tree.
#[inline(always)]
pub(crate) fn lane_tree<V: F8>(a: [V; 8]) -> V {
    a[0].add(a[1]).add(a[2].add(a[3])).add(a[4].add(a[5]).add(a[6].add(a[7])))
}

/// Which exp a log-sum-exp takes: a type rather than a closure, because a closure with an exp
/// in it is not inlined, and outside the `Avx2` entry point the intrinsics become calls (4x
/// slower, measured).
pub(crate) trait Exp {
    fn of<V: F8>(x: V) -> V;
}
/// `F8::exp`, `F8::exp_fused` and `F8::exp2_nonpositive`.
pub(crate) struct Plain;
pub(crate) struct Fused;
pub(crate) struct Base2;
impl Exp for Plain {
    #[inline(always)]
    fn of<V: F8>(x: V) -> V {
        x.exp()
    }
}
impl Exp for Fused {
    #[inline(always)]
    fn of<V: F8>(x: V) -> V {
        x.exp_fused()
    }
}
impl Exp for Base2 {
    #[inline(always)]
    fn of<V: F8>(x: V) -> V {
        x.exp2_nonpositive()
    }
}

/// Log-sum-exps of 8 outputs at once, `term(k)` the k-th of each output's m terms (evaluated
/// twice: for the maximum, from `init`, then for the exps): the exps summed in lanes k mod 8
/// and combined by `lanes`, as one shader invocation sums one output. Returns (maximum, sum).
#[inline(always)]
pub(crate) fn lse_columns<V: F8, E: Exp>(m: usize, init: f32, term: impl Fn(usize) -> V) -> (V, V) {
    let mut mx = V::splat(init);
    for k in 0..m {
        mx = term(k).max(mx);
    }
    let mut acc = [V::splat(0.0); 8];
    for k in 0..m {
        acc[k % 8] = acc[k % 8].add(E::of(term(k).sub(mx)));
    }
    (mx, lane_tree(acc))
}

/// Log-sum-exp of one output's m terms, 8 at a time, `term(i)` the terms i..i + 8 (lane = index
/// mod 8): the maximum (from `init`), then the exps summed in those lanes and combined by
/// `lanes`. Returns (maximum, sum).
#[inline(always)]
pub(crate) fn lse_row<V: F8, E: Exp>(m: usize, init: f32, term: impl Fn(usize) -> V) -> (f32, f32) {
    let mut mx = V::splat(init);
    for i in (0..m).step_by(8) {
        mx = term(i).max(mx);
    }
    let mx = mx.array().iter().fold(init, |a, &b| if b > a { b } else { a });
    let mut acc = V::splat(0.0);
    for i in (0..m).step_by(8) {
        acc = acc.add(E::of(term(i).sub(V::splat(mx))));
    }
    (mx, acc.lane_sum())
}

/// Portable lanes: each operation a loop over 8 values.
#[derive(Clone, Copy)]
pub(crate) struct Lanes([f32; 8]);

impl Lanes {
    #[inline(always)]
    fn map(self, f: impl Fn(f32) -> f32) -> Self {
        Lanes(std::array::from_fn(|k| f(self.0[k])))
    }
    #[inline(always)]
    fn zip(self, b: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        Lanes(std::array::from_fn(|k| f(self.0[k], b.0[k])))
    }
}

impl F8 for Lanes {
    #[inline(always)]
    fn splat(x: f32) -> Self {
        Lanes([x; 8])
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        Lanes(s[..8].try_into().unwrap())
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..8].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn array(self) -> [f32; 8] {
        self.0
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        self.zip(b, |a, b| a + b)
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        self.zip(b, |a, b| a - b)
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        self.zip(b, |a, b| a * b)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        Lanes(std::array::from_fn(|k| self.0[k].mul_add(b.0[k], c.0[k])))
    }
    #[inline(always)]
    fn neg_mul_add(self, b: Self, c: Self) -> Self {
        Lanes(std::array::from_fn(|k| (-self.0[k]).mul_add(b.0[k], c.0[k])))
    }
    #[inline(always)]
    fn max(self, b: Self) -> Self {
        self.zip(b, |a, b| if a > b { a } else { b })
    }
    #[inline(always)]
    fn min(self, b: Self) -> Self {
        self.zip(b, |a, b| if a < b { a } else { b })
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f32::sqrt)
    }
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|x| -x)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f32::abs)
    }
    #[inline(always)]
    fn select_eq(self, b: Self, x: Self, y: Self) -> Self {
        Lanes(std::array::from_fn(|k| if self.0[k] == b.0[k] { x.0[k] } else { y.0[k] }))
    }
    #[inline(always)]
    fn exp(self) -> Self {
        self.map(fm::exp)
    }
    #[inline(always)]
    fn exp_fused(self) -> Self {
        self.map(fm::exp_fused)
    }
    #[inline(always)]
    fn exp2_nonpositive(self) -> Self {
        self.map(fm::exp2_nonpositive)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        self.map(fm::ln)
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{EXP_MIN_ARG, F8, fm};
    use std::arch::x86_64::*;

    /// One AVX register. Only the kernels' `*_avx2` entry points, which the callers reach after
    /// detecting AVX2 and FMA at run time and which are compiled with both enabled, create one:
    /// that is what makes every `unsafe` intrinsic call below sound.
    #[derive(Clone, Copy)]
    pub(crate) struct Avx2(__m256);

    #[inline(always)]
    fn v(x: f32) -> __m256 {
        // SAFETY: see `Avx2`.
        unsafe { _mm256_set1_ps(x) }
    }

    impl Avx2 {
        /// 2^n for integral n in [-126, 127] (exp's scale, bits (n + 127) << 23).
        #[inline(always)]
        fn pow2(n: __m256) -> __m256 {
            // SAFETY: see `Avx2`.
            unsafe { _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(_mm256_cvttps_epi32(n), _mm256_set1_epi32(127)))) }
        }
        /// `if x >= min { p } else { 0 }`, as the exps end.
        #[inline(always)]
        fn at_least(x: __m256, min: f32, p: __m256) -> __m256 {
            // SAFETY: see `Avx2`.
            unsafe { _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(x, v(min)), p) }
        }
    }

    // SAFETY (every method): see `Avx2`.
    impl F8 for Avx2 {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            Avx2(v(x))
        }
        #[inline(always)]
        fn load(s: &[f32]) -> Self {
            let s = &s[..8];
            Avx2(unsafe { _mm256_loadu_ps(s.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, s: &mut [f32]) {
            let s = &mut s[..8];
            unsafe { _mm256_storeu_ps(s.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn array(self) -> [f32; 8] {
            let mut a = [0.0f32; 8];
            self.store(&mut a);
            a
        }
        #[inline(always)]
        fn add(self, b: Self) -> Self {
            Avx2(unsafe { _mm256_add_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn sub(self, b: Self) -> Self {
            Avx2(unsafe { _mm256_sub_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn mul(self, b: Self) -> Self {
            Avx2(unsafe { _mm256_mul_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            Avx2(unsafe { _mm256_fmadd_ps(self.0, b.0, c.0) })
        }
        #[inline(always)]
        fn neg_mul_add(self, b: Self, c: Self) -> Self {
            Avx2(unsafe { _mm256_fnmadd_ps(self.0, b.0, c.0) })
        }
        #[inline(always)]
        fn max(self, b: Self) -> Self {
            // maxps returns its second operand unless the first is greater, as the select does.
            Avx2(unsafe { _mm256_max_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn min(self, b: Self) -> Self {
            Avx2(unsafe { _mm256_min_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            Avx2(unsafe { _mm256_sqrt_ps(self.0) })
        }
        #[inline(always)]
        fn neg(self) -> Self {
            Avx2(unsafe { _mm256_xor_ps(self.0, v(-0.0)) })
        }
        #[inline(always)]
        fn abs(self) -> Self {
            Avx2(unsafe { _mm256_andnot_ps(v(-0.0), self.0) })
        }
        #[inline(always)]
        fn select_eq(self, b: Self, x: Self, y: Self) -> Self {
            Avx2(unsafe { _mm256_blendv_ps(y.0, x.0, _mm256_cmp_ps::<_CMP_EQ_OQ>(self.0, b.0)) })
        }
        #[inline(always)]
        fn exp(self) -> Self {
            unsafe {
                // f32::max/min pick the number over a NaN; maxps/minps pick their second operand.
                let xc = _mm256_min_ps(_mm256_max_ps(self.0, v(EXP_MIN_ARG)), v(88.0));
                let n = _mm256_floor_ps(_mm256_add_ps(_mm256_mul_ps(xc, v(fm::LOG2E)), v(0.5)));
                let r = _mm256_sub_ps(_mm256_sub_ps(xc, _mm256_mul_ps(n, v(fm::LN2_HI))), _mm256_mul_ps(n, v(fm::LN2_LO)));
                let r2 = _mm256_mul_ps(r, r);
                let lin = |a: f32, b: f32| _mm256_add_ps(v(a), _mm256_mul_ps(v(b), r));
                let hi = _mm256_add_ps(lin(fm::E2, fm::E3), _mm256_mul_ps(r2, lin(fm::E4, fm::E5)));
                let p = _mm256_add_ps(lin(fm::E0, fm::E1), _mm256_mul_ps(r2, hi));
                Avx2(Self::at_least(self.0, EXP_MIN_ARG, _mm256_mul_ps(p, Self::pow2(n))))
            }
        }
        #[inline(always)]
        fn exp_fused(self) -> Self {
            unsafe {
                let xc = _mm256_min_ps(_mm256_max_ps(self.0, v(EXP_MIN_ARG)), v(88.0));
                let n = _mm256_floor_ps(_mm256_fmadd_ps(xc, v(fm::LOG2E), v(0.5)));
                let r = _mm256_fnmadd_ps(n, v(fm::LN2_LO), _mm256_fnmadd_ps(n, v(fm::LN2_HI), xc));
                let r2 = _mm256_mul_ps(r, r);
                let lin = |a: f32, b: f32| _mm256_fmadd_ps(v(a), r, v(b));
                let p = _mm256_fmadd_ps(r2, _mm256_fmadd_ps(r2, lin(fm::E5, fm::E4), lin(fm::E3, fm::E2)), lin(fm::E1, fm::E0));
                Avx2(Self::at_least(self.0, EXP_MIN_ARG, _mm256_mul_ps(p, Self::pow2(n))))
            }
        }
        #[inline(always)]
        fn exp2_nonpositive(self) -> Self {
            unsafe {
                let t = _mm256_add_ps(self.0, v(fm::ROUNDING));
                let f = _mm256_sub_ps(self.0, _mm256_sub_ps(t, v(fm::ROUNDING)));
                let mut p = v(fm::X5);
                for c in [fm::X4, fm::X3, fm::X2, fm::X1, fm::X0] {
                    p = _mm256_fmadd_ps(p, f, v(c));
                }
                let scale = _mm256_castsi256_ps(_mm256_add_epi32(_mm256_slli_epi32::<23>(_mm256_castps_si256(t)), _mm256_set1_epi32(127 << 23)));
                Avx2(Self::at_least(self.0, fm::EXP2_MIN_ARG, _mm256_mul_ps(p, scale)))
            }
        }
        #[inline(always)]
        fn ln(self) -> Self {
            unsafe {
                let xc = _mm256_max_ps(self.0, v(f32::MIN_POSITIVE));
                let bits = _mm256_castps_si256(xc);
                let e = _mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_srli_epi32::<23>(bits), _mm256_set1_epi32(127)));
                let m = _mm256_castsi256_ps(_mm256_or_si256(_mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)), _mm256_set1_epi32(0x3f80_0000)));
                let big = _mm256_cmp_ps::<_CMP_GT_OQ>(m, v(fm::SQRT2));
                let m = _mm256_blendv_ps(m, _mm256_mul_ps(m, v(0.5)), big);
                let e = _mm256_blendv_ps(e, _mm256_add_ps(e, v(1.0)), big);
                let s = _mm256_div_ps(_mm256_sub_ps(m, v(1.0)), _mm256_add_ps(m, v(1.0)));
                let s2 = _mm256_mul_ps(s, s);
                let step = |c: f32, t: __m256| _mm256_add_ps(v(c), _mm256_mul_ps(s2, t));
                let poly = step(1.0, step(fm::T3, step(fm::T5, _mm256_add_ps(v(fm::T7), _mm256_mul_ps(s2, v(fm::T9))))));
                let series = _mm256_mul_ps(_mm256_mul_ps(v(2.0), s), poly);
                Avx2(_mm256_add_ps(_mm256_mul_ps(e, v(fm::LN2)), series))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Arguments across the ranges the kernels use, and the edges: exp's cut-off, subnormal and
    /// non-positive logs, NaN.
    fn arguments() -> Vec<f32> {
        let mut v: Vec<f32> = (0..4000).map(|i| -100.0 + i as f32 * 0.0517).collect();
        v.extend((0..2000).map(|i| f32::from_bits(0x0000_1000 + i * 0x0004_1a3b)));
        v.extend((0..4000).map(|i| -130.0 + i as f32 * 0.0327));
        v.extend([fm::EXP2_MIN_ARG, fm::EXP2_MIN_ARG - 1e-5, 1e-7, EXP_MIN_ARG, EXP_MIN_ARG - 1e-5, 0.0, -0.0, f32::MIN_POSITIVE, 88.0, 100.0, f32::NAN, -3.0e38]);
        while v.len() % 8 != 0 {
            v.push(1.0);
        }
        v
    }

    fn check<V: F8>(name: &str, f: impl Fn(V) -> V, scalar: impl Fn(f32) -> f32) {
        for x8 in arguments().chunks_exact(8) {
            let got = f(V::load(x8)).array();
            for k in 0..8 {
                assert_eq!(got[k].to_bits(), scalar(x8[k]).to_bits(), "{name}({}) ", x8[k]);
            }
        }
    }

    fn all_functions<V: F8>() {
        check::<V>("exp", V::exp, fm::exp);
        check::<V>("exp_fused", V::exp_fused, fm::exp_fused);
        check::<V>("exp2_nonpositive", V::exp2_nonpositive, fm::exp2_nonpositive);
        check::<V>("ln", V::ln, fm::ln);
        check::<V>("sqrt", V::sqrt, f32::sqrt);
        check::<V>("neg", V::neg, |x| -x);
        check::<V>("abs", V::abs, f32::abs);
    }

    #[test]
    fn portable_lanes_give_the_scalar_bits() {
        all_functions::<Lanes>();
    }

    struct AllFunctions;
    impl Kernel for AllFunctions {
        type Out = ();
        fn run<V: F8>(self) {
            all_functions::<V>()
        }
    }

    #[test]
    fn the_lanes_this_cpu_runs_give_the_scalar_bits() {
        avx2_for_test();
        dispatch(AllFunctions);
    }
}
