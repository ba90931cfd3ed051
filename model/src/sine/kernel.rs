//! The f32 sin/cos kernel on slices: one Cody-Waite range reduction and two short
//! polynomials per element, branch-free so that it vectorises for the widest vector unit
//! ([`crate::simd`]), with libm for chunks out of the reduction's range. Apart from the
//! backend ops ([`super`]) because it knows nothing of tensors: slices in, slices out.
/// Above this |x| (or for non-finite x) the chunk goes to libm: the three-part reduction
/// is exact to ~1 ulp only while j = round(x 2/pi) has few bits.
pub const REDUCTION_LIMIT: f32 = 4096.0;

use std::mem::MaybeUninit;

/// sin and/or cos of every x, written to every element of `sin` / `cos` (same length as
/// `x`; they need not be initialised).
pub fn sin_cos(
    x: &[f32],
    sin: Option<&mut [MaybeUninit<f32>]>,
    cos: Option<&mut [MaybeUninit<f32>]>,
) {
    // Not `all`: without its early exit the check vectorises (NaN counts as out of range).
    let in_range = x
        .iter()
        .fold(true, |ok, v| ok & (v.abs() <= REDUCTION_LIMIT));
    if !in_range {
        if let Some(s) = sin {
            s.iter_mut().zip(x).for_each(|(o, v)| {
                o.write(v.sin());
            });
        }
        if let Some(c) = cos {
            c.iter_mut().zip(x).for_each(|(o, v)| {
                o.write(v.cos());
            });
        }
        return;
    }
    match (sin, cos) {
        (Some(s), Some(c)) => dispatch::<true, true>(x, s, c),
        (Some(s), None) => dispatch::<true, false>(x, s, &mut []),
        (None, Some(c)) => dispatch::<false, true>(x, &mut [], c),
        (None, None) => {}
    }
}

type Out<'a> = &'a mut [MaybeUninit<f32>];

fn dispatch<const S: bool, const C: bool>(x: &[f32], s: Out, c: Out) {
    crate::simd::widest(SinCos::<S, C> { x, s, c })
}

/// sin (S) and/or cos (C) of `x` into `s` / `c`, as a kernel for the widest vector unit.
struct SinCos<'a, const S: bool, const C: bool> {
    x: &'a [f32],
    s: Out<'a>,
    c: Out<'a>,
}

impl<const S: bool, const C: bool> crate::simd::Kernel for SinCos<'_, S, C> {
    type Out = ();
    #[inline(always)]
    fn run(self) {
        portable::<S, C>(self.x, self.s, self.c)
    }
}

/// Branch-free per element and free of bounds checks (zipped iterators), so that the
/// compiler vectorises each loop for the enabled instruction set.
#[inline(always)]
fn portable<const S: bool, const C: bool>(x: &[f32], s: Out, c: Out) {
    match (S, C) {
        (true, true) => {
            for ((v, so), co) in x.iter().zip(s.iter_mut()).zip(c.iter_mut()) {
                let (sv, cv) = sin_cos_one(*v);
                so.write(sv);
                co.write(cv);
            }
        }
        (true, false) => {
            for (v, so) in x.iter().zip(s.iter_mut()) {
                so.write(sin_cos_one(*v).0);
            }
        }
        (false, true) => {
            for (v, co) in x.iter().zip(c.iter_mut()) {
                co.write(sin_cos_one(*v).1);
            }
        }
        (false, false) => {}
    }
}

/// (sin x, cos x) for |x| <= [`REDUCTION_LIMIT`], which the callers guarantee.
#[inline(always)]
fn sin_cos_one(x: f32) -> (f32, f32) {
    // x = j pi/2 + r, |r| <= pi/4; pi/2 in three parts whose products with j are exact.
    const P1: f32 = 1.570_312_5;
    const P2: f32 = 4.837_513e-4; // 4058 / 2^23, exactly representable
    const P3: f32 = 7.549_79e-8;
    let j = (x * std::f32::consts::FRAC_2_PI).round_ties_even();
    let r = ((x - j * P1) - j * P2) - j * P3;
    let z = r * r;
    // Cephes sinf / cosf on [-pi/4, pi/4].
    let sin_r = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r;
    let cos_r =
        ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    // SAFETY: |j| <= REDUCTION_LIMIT 2/pi + 1, far inside i32 (the callers check the
    // range): the plain conversion, which vectorises where a saturating `as` does not.
    let q: i32 = unsafe { j.to_int_unchecked() };
    let swap = q & 1 != 0;
    let (a, b) = if swap { (cos_r, sin_r) } else { (sin_r, cos_r) };
    let sin_sign = if q & 2 != 0 { -1.0 } else { 1.0 };
    let cos_sign = if q.wrapping_add(1) & 2 != 0 {
        -1.0
    } else {
        1.0
    };
    (a * sin_sign, b * cos_sign)
}

#[cfg(test)]
mod tests {
    use super::REDUCTION_LIMIT;
    use std::mem::MaybeUninit;

    /// The kernel on plain slices (initialised outputs are valid uninitialised ones).
    fn sin_cos(x: &[f32], sin: Option<&mut [f32]>, cos: Option<&mut [f32]>) {
        let as_uninit = |s: &mut [f32]| -> &mut [MaybeUninit<f32>] {
            // SAFETY: MaybeUninit<f32> has f32's layout; the kernel only writes.
            unsafe { &mut *(s as *mut [f32] as *mut [MaybeUninit<f32>]) }
        };
        super::sin_cos(x, sin.map(as_uninit), cos.map(as_uninit));
    }

    /// Distance in units in the last place at the f64 value's magnitude (floored at 2^-24,
    /// where f32 results near a zero of sin are limited by the reduction's absolute error).
    fn ulps(a: f32, exact: f64) -> f64 {
        let scale = exact.abs().max(1.0 / 16_777_216.0 * 8.0);
        let ulp = scale * f64::from(f32::EPSILON);
        (f64::from(a) - exact).abs() / ulp
    }

    #[test]
    fn kernel_matches_f64_within_two_ulp() {
        // A dense sweep near 0 and a spread one up to the reduction limit.
        let mut xs: Vec<f32> = (-20_000..20_000).map(|i| i as f32 * 1.37e-4).collect();
        xs.extend((-20_000..=20_000).map(|i| i as f32 * (REDUCTION_LIMIT / 20_000.0) * 0.9997));
        let mut s = vec![0f32; xs.len()];
        let mut c = vec![0f32; xs.len()];
        sin_cos(&xs, Some(&mut s), Some(&mut c));
        let mut worst = 0.0f64;
        for ((&x, &sv), &cv) in xs.iter().zip(&s).zip(&c) {
            let x64 = f64::from(x);
            worst = worst.max(ulps(sv, x64.sin())).max(ulps(cv, x64.cos()));
        }
        assert!(worst <= 2.0, "worst error {worst:.2} ulp");
    }

    #[test]
    fn out_of_range_and_special_values_follow_libm() {
        let xs = [1e5f32, -3e7, f32::INFINITY, f32::NAN, 0.0, -0.0];
        let mut s = vec![0f32; xs.len()];
        let mut c = vec![0f32; xs.len()];
        sin_cos(&xs, Some(&mut s), Some(&mut c));
        for ((x, sv), cv) in xs.iter().zip(&s).zip(&c) {
            assert!(sv.to_bits() == x.sin().to_bits() || (sv.is_nan() && x.sin().is_nan()));
            assert!(cv.to_bits() == x.cos().to_bits() || (cv.is_nan() && x.cos().is_nan()));
        }
    }

    #[test]
    fn only_the_asked_outputs_are_written() {
        let xs = [0.3f32, 1.1, -2.0];
        let mut c = vec![7f32; 3];
        sin_cos(&xs, None, Some(&mut c));
        for (x, cv) in xs.iter().zip(&c) {
            assert!((cv - x.cos()).abs() < 1e-6);
        }
    }
}
