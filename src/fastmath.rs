//! `exp` and `ln` written with + - * and bit operations only, operation for operation the same
//! as `shaders/common.wgsl`. Using these on both engines, instead of each platform's own `exp`,
//! makes the CPU and GPU compute the same bits where the GPU does not contract a*b+c into an FMA
//! (lavapipe does not), and it fixes the subnormal range by construction: arguments below
//! `EXP_MIN_ARG` give exactly 0 on both engines.

pub const EXP_MIN_ARG: f32 = -87.0;
/// Arguments above this are clamped to it (e^88 is still a finite f32).
pub const EXP_MAX_ARG: f32 = 88.0;
// Constants as bit patterns, emitted into the shaders from these values
// (`bp::types::wgsl_constants`), so no literal is rounded twice.
pub(crate) const LOG2E: f32 = f32::from_bits(0x3fb8_aa3b);
// Cody-Waite split of ln 2: the high part has few mantissa bits so n * LN2_HI is exact.
pub(crate) const LN2_HI: f32 = f32::from_bits(0x3f31_7200);
pub(crate) const LN2_LO: f32 = f32::from_bits(0x35bf_be8e);
pub(crate) const LN2: f32 = f32::from_bits(0x3f31_7218);
pub(crate) const SQRT2: f32 = f32::from_bits(0x3fb5_04f3);
// Near-minimax degree-5 polynomial for e^r on [-ln2/2, ln2/2] (relative error 1.35e-7),
// fitted by iteratively reweighted least squares and rounded to f32.
pub(crate) const E0: f32 = f32::from_bits(0x3f80_0001);
pub(crate) const E1: f32 = f32::from_bits(0x3f7f_fffb);
pub(crate) const E2: f32 = f32::from_bits(0x3eff_fe8d);
pub(crate) const E3: f32 = f32::from_bits(0x3e2a_ad0c);
pub(crate) const E4: f32 = f32::from_bits(0x3d2b_af77);
pub(crate) const E5: f32 = f32::from_bits(0x3c07_f2de);
pub(crate) const T3: f32 = f32::from_bits(0x3eaa_aaab);
pub(crate) const T5: f32 = f32::from_bits(0x3e4c_cccd);
pub(crate) const T7: f32 = f32::from_bits(0x3e12_4925);
pub(crate) const T9: f32 = f32::from_bits(0x3de3_8e39);

/// e^x, relative error below 3e-7 for x in [-87, 88]; 0 for x < -87 (and for NaN).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // max/min (not clamp) so that NaN becomes EXP_MIN_ARG here and 0 below.
    let xc = x.max(EXP_MIN_ARG).min(EXP_MAX_ARG);
    let n = (xc * LOG2E + 0.5).floor();
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    // Estrin's scheme: a shorter dependency chain than Horner's, which is what bounds the
    // speed of the BP kernels on a CPU.
    let r2 = r * r;
    let p = (E0 + E1 * r) + r2 * ((E2 + E3 * r) + r2 * (E4 + E5 * r));
    // SAFETY: n is an integer in [-126, 128], so the conversion is exact and in range. (A
    // saturating `as` would keep the loop from vectorising.)
    let ni: i32 = unsafe { n.to_int_unchecked() };
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    if x >= EXP_MIN_ARG { p * scale } else { 0.0 }
}

/// `exp` with its multiply-adds fused (`mul_add`), operation for operation `fast_exp_fused` in
/// `shaders/common.wgsl`: 8 fused operations in place of 16 multiplies and adds, for the M^3
/// kernels (temporal, chain), where exp is half the time. A fused multiply-add rounds once on
/// every engine that has one; on x86 call it where the caller enables the `fma` target
/// feature (without it `mul_add` becomes a library call: correct, much slower).
#[inline(always)]
pub fn exp_fused(x: f32) -> f32 {
    let xc = x.max(EXP_MIN_ARG).min(EXP_MAX_ARG);
    let n = xc.mul_add(LOG2E, 0.5).floor();
    let r = (-n).mul_add(LN2_LO, (-n).mul_add(LN2_HI, xc));
    let r2 = r * r;
    let p = r2.mul_add(r2.mul_add(E5.mul_add(r, E4), E3.mul_add(r, E2)), E1.mul_add(r, E0));
    // SAFETY: as in `exp`.
    let ni: i32 = unsafe { n.to_int_unchecked() };
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    if x >= EXP_MIN_ARG { p * scale } else { 0.0 }
}

/// Degree-5 polynomial for 2^f on [-1/2, 1/2] (relative error 1.8e-7 evaluated in f32 by
/// Horner's scheme with fused multiply-adds), fitted by reweighted least squares, rounded to
/// f32 and tuned by an ulp.
pub(crate) const X0: f32 = f32::from_bits(0x3f80_0001);
pub(crate) const X1: f32 = f32::from_bits(0x3f31_7215);
pub(crate) const X2: f32 = f32::from_bits(0x3e75_fc8b);
pub(crate) const X3: f32 = f32::from_bits(0x3d63_5b72);
pub(crate) const X4: f32 = f32::from_bits(0x3c1e_8629);
pub(crate) const X5: f32 = f32::from_bits(0x3aae_046d);
/// 1.5 * 2^23: y + this rounds y to the nearest integer (ties to even) for |y| < 2^22.
pub(crate) const ROUNDING: f32 = 12_582_912.0;
/// `exp2_nonpositive` is 0 below this: 2^-125 times the polynomial is still a normal f32.
pub const EXP2_MIN_ARG: f32 = -125.0;

/// 2^y for y <= 0 (or an ulp above), exactly 0 below `EXP2_MIN_ARG` and for NaN; relative
/// error below 2.5e-7. For the flooding kernel's sums, whose arguments are a log2 term minus its
/// sum's maximum: 12 operations where `exp_fused` takes 16, since the argument needs no
/// clamping and, in base 2, no Cody-Waite reduction (`y - n` is exact). `shaders/temporal.wgsl`
/// (fast_exp2) computes the same bits with `round`; adding `ROUNDING` here is the same rounding
/// without a round instruction, and its bits hold n for the scale.
#[inline(always)]
pub fn exp2_nonpositive(y: f32) -> f32 {
    let t = y + ROUNDING;
    let n = t - ROUNDING;
    let f = y - n;
    let p = X5.mul_add(f, X4).mul_add(f, X3).mul_add(f, X2).mul_add(f, X1).mul_add(f, X0);
    // t's bits are those of ROUNDING plus n; shifted left by 23, only n << 23 is left (the
    // constant's low 9 bits are 0).
    let scale = f32::from_bits((t.to_bits() << 23).wrapping_add(127 << 23));
    if y >= EXP2_MIN_ARG { p * scale } else { 0.0 }
}

/// Natural log for positive normal x; values at or below the smallest normal f32 give
/// ln(f32::MIN_POSITIVE) (about -87.34), the same as the GPU.
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let xc = x.max(f32::MIN_POSITIVE);
    let bits = xc.to_bits();
    let mut e = ((bits >> 23) as i32 - 127) as f32;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    if m > SQRT2 {
        m *= 0.5;
        e += 1.0;
    }
    // ln m = 2 atanh(s), s = (m - 1) / (m + 1), |s| <= 0.1716.
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let series = 2.0 * s * (1.0 + s2 * (T3 + s2 * (T5 + s2 * (T7 + s2 * T9))));
    e * LN2 + series
}

/// ln(sum_i e^{x_i}) with the maximum subtracted, summed in index order.
pub fn log_sum_exp(xs: &[f32]) -> f32 {
    let mx = xs.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let mut s = 0.0f32;
    for &x in xs {
        s += exp(x - mx);
    }
    mx + ln(s)
}

/// Subtract the log-sum-exp, so that the values are a normalised log distribution.
pub fn normalise(xs: &mut [f32]) {
    let z = log_sum_exp(xs);
    for x in xs {
        *x -= z;
    }
}

/// ln(1 + e^x), stable for any x.
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + ln(1.0 + exp(-x.abs()))
}

/// The first guess of `recip`: its bits minus x's.
pub(crate) const RECIP_MAGIC: u32 = 0x7ef3_11c7;

/// 1 / x for normal positive x, relative error below 3e-7: a bit-level first guess and three
/// Newton steps, + - * only. GPU compilers may lower `a / b` to `a * rcp(b)` with their own
/// rounding (lavapipe does); this gives the same bits on both engines.
#[inline(always)]
pub fn recip(x: f32) -> f32 {
    let mut r = f32::from_bits(RECIP_MAGIC.wrapping_sub(x.to_bits()));
    r = r * (2.0 - x * r);
    r = r * (2.0 - x * r);
    r * (2.0 - x * r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recip_is_accurate_over_the_normal_range() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = 1e-30f32 * 1.0007f32.powi(i / 2) * (1.0 + (i % 97) as f32 / 97.0);
            worst = worst.max(((recip(x) as f64) * (x as f64) - 1.0).abs());
        }
        assert!(worst < 3e-7, "recip rel err {worst}");
    }

    #[test]
    fn exp_and_ln_are_accurate() {
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..200_000 {
            let x = -87.0 + 175.0 * i as f32 / 200_000.0;
            for e in [exp(x), exp_fused(x)] {
                worst.0 = worst.0.max(((e as f64 - (x as f64).exp()) / (x as f64).exp()).abs());
            }
            let y = 1e-37f32 * 1.0007f32.powi(i / 2) + i as f32;
            let err = (ln(y) as f64 - (y as f64).ln()).abs();
            worst.1 = worst.1.max(err / (y as f64).ln().abs().max(1.0));
        }
        assert!(worst.0 < 3e-7, "exp rel err {}", worst.0);
        assert!(worst.1 < 3e-7, "ln err {}", worst.1);
        for f in [exp, exp_fused] {
            assert_eq!(f(-87.5), 0.0);
            assert_eq!(f(f32::NEG_INFINITY), 0.0);
            assert_eq!(f(f32::NAN), 0.0);
        }
        assert!((ln(0.0) - f32::MIN_POSITIVE.ln()).abs() < 1e-4);
    }

    #[test]
    fn exp2_nonpositive_is_accurate_and_exactly_zero_below_its_range() {
        let mut worst = 0.0f64;
        for i in 0..=500_000 {
            let y = EXP2_MIN_ARG * i as f32 / 500_000.0;
            let want = (y as f64).exp2();
            worst = worst.max(((exp2_nonpositive(y) as f64 - want) / want).abs());
        }
        assert!(worst < 2.5e-7, "exp2 rel err {worst}");
        // An ulp above 0, as a row's maximum minus its rounded self can be.
        assert!((exp2_nonpositive(1e-7) - 1.0).abs() < 3e-7);
        assert!(exp2_nonpositive(EXP2_MIN_ARG).is_normal());
        for y in [EXP2_MIN_ARG - 1e-4, -1000.0, -3.0e38, f32::NEG_INFINITY, f32::NAN] {
            assert_eq!(exp2_nonpositive(y).to_bits(), 0, "2^{y}");
        }
    }

    #[test]
    fn log_sum_exp_handles_wide_ranges() {
        let xs = [-750.0, -3.0, -1000.0, -2.5];
        let expect = (-3.0f64).exp() + (-2.5f64).exp();
        assert!((log_sum_exp(&xs) as f64 - expect.ln()).abs() < 1e-6);
        assert!((softplus(30.0) - 30.0).abs() < 1e-6);
        assert!((softplus(-30.0) as f64 - (-30.0f64).exp()).abs() < 1e-12);
    }
}
