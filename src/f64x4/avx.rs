//! [`F64x4Avx`]: four `f64` lanes in one 256-bit AVX register, for the group step's AVX2 copy
//! only.
//!
//! Its hot operations (arithmetic, square root, compares, selects, masks) are `core::arch`
//! AVX intrinsics called from `#[inline(always)]` methods: LLVM inlines an intrinsic only into
//! a function compiled for AVX, so they become single instructions inside the
//! `#[target_feature(enable = "avx2")]` copy of the group step, where the values stay in ymm
//! registers from one operation to the next (the array type [`F64x4`] is repacked by the
//! vectoriser at every operation; measured slower). **Every use of a value of this type in
//! arithmetic must be inside a function compiled for AVX2 that runs only after
//! `is_x86_feature_detected!("avx2")`** (the lanes' dispatch, `lanes::in_lanes`); making,
//! splitting and copying values does not use AVX and is safe anywhere.
//!
//! The bits are those of `f64`: add, subtract, multiply, divide and square root are IEEE
//! correctly rounded in both; negation and `abs` flip or clear the sign bit as `f64` does;
//! compares are the ordered (`!=`: unordered) predicates Rust's operators use; `max` and `min`
//! (and everything off the hot path) go lane by lane through `f64`, as in [`F64x4`].

use super::{F64x4, M64x4};
use core::arch::x86_64::*;
use num_traits::{Num, One, Zero};
use simba::scalar::{Field, SubsetOf};
use simba::simd::{PrimitiveSimdValue, SimdBool, SimdComplexField, SimdPartialOrd, SimdRealField, SimdSigned, SimdValue};
use std::ops::{Add, AddAssign, BitAnd, BitOr, BitXor, Div, DivAssign, Mul, MulAssign, Neg, Not, Rem, RemAssign, Sub, SubAssign};

/// Four `f64` lanes in an AVX register (lane k: mill k of a group).
#[derive(Clone, Copy)]
#[repr(transparent)]
pub struct F64x4Avx(__m256d);

/// Four lane masks in an AVX register: each lane all ones (true) or zero (false).
#[derive(Clone, Copy)]
#[repr(transparent)]
pub struct M64x4Avx(__m256d);

impl F64x4Avx {
    /// The four lanes as an array (no AVX instruction needed).
    #[inline(always)]
    pub fn into_arr(self) -> [f64; 4] {
        // SAFETY: __m256d and [f64; 4] have the same size and every bit pattern is valid.
        unsafe { std::mem::transmute::<__m256d, [f64; 4]>(self.0) }
    }
    /// Lanes from an array (no AVX instruction needed).
    #[inline(always)]
    pub fn from_arr(a: [f64; 4]) -> Self {
        // SAFETY: as in into_arr.
        Self(unsafe { std::mem::transmute::<[f64; 4], __m256d>(a) })
    }
    #[inline(always)]
    fn lanes(self) -> F64x4 {
        F64x4(self.into_arr())
    }
    #[inline(always)]
    fn of(a: F64x4) -> Self {
        Self::from_arr(a.0)
    }
}

impl M64x4Avx {
    #[inline(always)]
    fn words(self) -> M64x4 {
        // SAFETY: __m256d and [u64; 4] have the same size and every bit pattern is valid.
        M64x4(unsafe { std::mem::transmute::<__m256d, [u64; 4]>(self.0) })
    }
    #[inline(always)]
    fn of(m: M64x4) -> Self {
        // SAFETY: as in words.
        Self(unsafe { std::mem::transmute::<[u64; 4], __m256d>(m.0) })
    }
}

impl std::fmt::Debug for F64x4Avx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("F64x4Avx").field(&self.into_arr()).finish()
    }
}

impl std::fmt::Debug for M64x4Avx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("M64x4Avx").field(&self.words().0).finish()
    }
}

impl Default for F64x4Avx {
    #[inline(always)]
    fn default() -> Self {
        Self::from_arr([0.0; 4])
    }
}

impl From<[f64; 4]> for F64x4Avx {
    #[inline(always)]
    fn from(a: [f64; 4]) -> Self {
        Self::from_arr(a)
    }
}

impl From<F64x4Avx> for [f64; 4] {
    #[inline(always)]
    fn from(a: F64x4Avx) -> Self {
        a.into_arr()
    }
}

// SAFETY (every `unsafe` block with an intrinsic below): the intrinsics need AVX, which the
// module's contract guarantees wherever arithmetic on these types runs (see the module docs).

// ---- the masks -------------------------------------------------------------------------------

macro_rules! mask_op {
    ($Trait:ident, $method:ident, $intrinsic:ident) => {
        impl $Trait for M64x4Avx {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                Self(unsafe { $intrinsic(self.0, rhs.0) })
            }
        }
    };
}
mask_op!(BitAnd, bitand, _mm256_and_pd);
mask_op!(BitOr, bitor, _mm256_or_pd);
mask_op!(BitXor, bitxor, _mm256_xor_pd);

impl Not for M64x4Avx {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        let ones = M64x4Avx::of(M64x4([u64::MAX; 4]));
        self ^ ones
    }
}

impl SimdValue for M64x4Avx {
    const LANES: usize = 4;
    type Element = bool;
    type SimdBool = Self;

    #[inline(always)]
    fn splat(val: bool) -> Self {
        Self::of(M64x4::splat(val))
    }
    #[inline(always)]
    fn extract(&self, i: usize) -> bool {
        self.words().extract(i)
    }
    #[inline(always)]
    unsafe fn extract_unchecked(&self, i: usize) -> bool {
        // SAFETY: the caller guarantees i < 4.
        unsafe { self.words().extract_unchecked(i) }
    }
    #[inline(always)]
    fn replace(&mut self, i: usize, val: bool) {
        let mut m = self.words();
        m.replace(i, val);
        *self = Self::of(m);
    }
    #[inline(always)]
    unsafe fn replace_unchecked(&mut self, i: usize, val: bool) {
        // SAFETY: the caller guarantees i < 4.
        unsafe {
            let mut m = self.words();
            m.replace_unchecked(i, val);
            *self = Self::of(m);
        }
    }
    #[inline(always)]
    fn select(self, cond: Self, other: Self) -> Self {
        Self(unsafe { _mm256_blendv_pd(other.0, self.0, cond.0) })
    }
}

impl PrimitiveSimdValue for M64x4Avx {}

impl SimdBool for M64x4Avx {
    #[inline(always)]
    fn bitmask(self) -> u64 {
        (unsafe { _mm256_movemask_pd(self.0) }) as u64
    }
    #[inline(always)]
    fn and(self) -> bool {
        self.all()
    }
    #[inline(always)]
    fn or(self) -> bool {
        self.any()
    }
    #[inline(always)]
    fn xor(self) -> bool {
        self.bitmask().count_ones() % 2 == 1
    }
    #[inline(always)]
    fn all(self) -> bool {
        self.bitmask() == 0b1111
    }
    #[inline(always)]
    fn any(self) -> bool {
        self.bitmask() != 0
    }
    #[inline(always)]
    fn none(self) -> bool {
        self.bitmask() == 0
    }
    #[inline(always)]
    fn if_else<Res: SimdValue<SimdBool = Self>>(self, if_value: impl FnOnce() -> Res, else_value: impl FnOnce() -> Res) -> Res {
        let a = if_value();
        a.select(self, else_value())
    }
    #[inline(always)]
    fn if_else2<Res: SimdValue<SimdBool = Self>>(
        self,
        if_value: impl FnOnce() -> Res,
        else_if: (impl FnOnce() -> Self, impl FnOnce() -> Res),
        else_value: impl FnOnce() -> Res,
    ) -> Res {
        let a = if_value();
        let (c1, b) = (else_if.0(), else_if.1());
        let c = else_value();
        a.select(self, b.select(c1, c))
    }
    #[inline(always)]
    fn if_else3<Res: SimdValue<SimdBool = Self>>(
        self,
        if_value: impl FnOnce() -> Res,
        else_if: (impl FnOnce() -> Self, impl FnOnce() -> Res),
        else_else_if: (impl FnOnce() -> Self, impl FnOnce() -> Res),
        else_value: impl FnOnce() -> Res,
    ) -> Res {
        let a = if_value();
        let (c1, b) = (else_if.0(), else_if.1());
        let (c2, c) = (else_else_if.0(), else_else_if.1());
        let d = else_value();
        a.select(self, b.select(c1, c.select(c2, d)))
    }
}

// ---- the values: arithmetic ------------------------------------------------------------------

macro_rules! value_op {
    ($Trait:ident, $method:ident, $Assign:ident, $assign:ident, $intrinsic:ident) => {
        impl $Trait for F64x4Avx {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                Self(unsafe { $intrinsic(self.0, rhs.0) })
            }
        }
        impl $Assign for F64x4Avx {
            #[inline(always)]
            fn $assign(&mut self, rhs: Self) {
                *self = Self(unsafe { $intrinsic(self.0, rhs.0) });
            }
        }
    };
}
value_op!(Add, add, AddAssign, add_assign, _mm256_add_pd);
value_op!(Sub, sub, SubAssign, sub_assign, _mm256_sub_pd);
value_op!(Mul, mul, MulAssign, mul_assign, _mm256_mul_pd);
value_op!(Div, div, DivAssign, div_assign, _mm256_div_pd);

impl Rem for F64x4Avx {
    type Output = Self;
    #[inline(always)]
    fn rem(self, rhs: Self) -> Self {
        Self::of(self.lanes() % rhs.lanes())
    }
}

impl RemAssign for F64x4Avx {
    #[inline(always)]
    fn rem_assign(&mut self, rhs: Self) {
        *self = *self % rhs;
    }
}

impl Neg for F64x4Avx {
    type Output = Self;
    /// The sign bit flipped, as `f64`'s negation.
    #[inline(always)]
    fn neg(self) -> Self {
        Self(unsafe { _mm256_xor_pd(self.0, Self::splat(-0.0).0) })
    }
}

impl PartialEq for F64x4Avx {
    #[inline(always)]
    fn eq(&self, other: &Self) -> bool {
        self.into_arr() == other.into_arr()
    }
}

impl Zero for F64x4Avx {
    #[inline(always)]
    fn zero() -> Self {
        Self::from_arr([0.0; 4])
    }
    #[inline(always)]
    fn is_zero(&self) -> bool {
        self.lanes().is_zero()
    }
}

impl One for F64x4Avx {
    #[inline(always)]
    fn one() -> Self {
        Self::from_arr([1.0; 4])
    }
}

impl Num for F64x4Avx {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::splat)
    }
}

impl Field for F64x4Avx {}

impl SimdValue for F64x4Avx {
    const LANES: usize = 4;
    type Element = f64;
    type SimdBool = M64x4Avx;

    /// Made through memory, so that a constant needs no AVX instruction outside the AVX2 copy.
    #[inline(always)]
    fn splat(val: f64) -> Self {
        Self::from_arr([val; 4])
    }
    #[inline(always)]
    fn extract(&self, i: usize) -> f64 {
        self.into_arr()[i]
    }
    #[inline(always)]
    unsafe fn extract_unchecked(&self, i: usize) -> f64 {
        // SAFETY: the caller guarantees i < 4.
        unsafe { *self.into_arr().get_unchecked(i) }
    }
    #[inline(always)]
    fn replace(&mut self, i: usize, val: f64) {
        let mut a = self.into_arr();
        a[i] = val;
        *self = Self::from_arr(a);
    }
    #[inline(always)]
    unsafe fn replace_unchecked(&mut self, i: usize, val: f64) {
        // SAFETY: the caller guarantees i < 4.
        unsafe {
            let mut a = self.into_arr();
            *a.get_unchecked_mut(i) = val;
            *self = Self::from_arr(a);
        }
    }
    /// `self` where `cond`, else `other` (a blend: every bit is the chosen lane's own).
    #[inline(always)]
    fn select(self, cond: M64x4Avx, other: Self) -> Self {
        Self(unsafe { _mm256_blendv_pd(other.0, self.0, cond.0) })
    }
}

impl PrimitiveSimdValue for F64x4Avx {}

impl SubsetOf<F64x4Avx> for F64x4Avx {
    #[inline(always)]
    fn to_superset(&self) -> Self {
        *self
    }
    #[inline(always)]
    fn from_superset_unchecked(element: &Self) -> Self {
        *element
    }
    #[inline(always)]
    fn is_in_subset(_: &Self) -> bool {
        true
    }
}

impl SubsetOf<F64x4Avx> for f64 {
    #[inline(always)]
    fn to_superset(&self) -> F64x4Avx {
        F64x4Avx::splat(*self)
    }
    #[inline(always)]
    fn from_superset_unchecked(element: &F64x4Avx) -> Self {
        element.extract(0)
    }
    #[inline(always)]
    fn is_in_subset(element: &F64x4Avx) -> bool {
        <f64 as SubsetOf<F64x4>>::is_in_subset(&element.lanes())
    }
}

impl SubsetOf<F64x4Avx> for f32 {
    #[inline(always)]
    fn to_superset(&self) -> F64x4Avx {
        F64x4Avx::splat(*self as f64)
    }
    #[inline(always)]
    fn from_superset_unchecked(element: &F64x4Avx) -> Self {
        element.extract(0) as f32
    }
    #[inline(always)]
    fn is_in_subset(element: &F64x4Avx) -> bool {
        <f32 as SubsetOf<F64x4>>::is_in_subset(&element.lanes())
    }
}

// ---- the values: order and sign --------------------------------------------------------------

macro_rules! compare {
    ($($name:ident => $predicate:ident),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name(self, other: Self) -> M64x4Avx {
                M64x4Avx(unsafe { _mm256_cmp_pd::<$predicate>(self.0, other.0) })
            }
        )*
    };
}

impl SimdPartialOrd for F64x4Avx {
    // Ordered and quiet, as Rust's <, <=, >, >=, == (false when a lane is NaN); != is
    // unordered-or-not-equal (true when a lane is NaN), as Rust's !=.
    compare!(
        simd_gt => _CMP_GT_OQ,
        simd_lt => _CMP_LT_OQ,
        simd_ge => _CMP_GE_OQ,
        simd_le => _CMP_LE_OQ,
        simd_eq => _CMP_EQ_OQ,
        simd_ne => _CMP_NEQ_UQ,
    );
    /// [`f64::max`] lane by lane (as the f64 path's `simd_max`).
    #[inline(always)]
    fn simd_max(self, other: Self) -> Self {
        Self::of(self.lanes().simd_max(other.lanes()))
    }
    /// [`f64::min`] lane by lane (as the f64 path's `simd_min`).
    #[inline(always)]
    fn simd_min(self, other: Self) -> Self {
        Self::of(self.lanes().simd_min(other.lanes()))
    }
    #[inline(always)]
    fn simd_clamp(self, min: Self, max: Self) -> Self {
        self.simd_max(min).simd_min(max)
    }
    #[inline(always)]
    fn simd_horizontal_min(self) -> f64 {
        self.lanes().simd_horizontal_min()
    }
    #[inline(always)]
    fn simd_horizontal_max(self) -> f64 {
        self.lanes().simd_horizontal_max()
    }
}

impl SimdSigned for F64x4Avx {
    /// The sign bit cleared, as [`f64::abs`].
    #[inline(always)]
    fn simd_abs(&self) -> Self {
        Self(unsafe { _mm256_andnot_pd(Self::splat(-0.0).0, self.0) })
    }
    #[inline(always)]
    fn simd_abs_sub(&self, other: &Self) -> Self {
        Self::of(self.lanes().simd_abs_sub(&other.lanes()))
    }
    #[inline(always)]
    fn simd_signum(&self) -> Self {
        Self::of(self.lanes().simd_signum())
    }
    #[inline(always)]
    fn is_simd_positive(&self) -> M64x4Avx {
        M64x4Avx::of(self.lanes().is_simd_positive())
    }
    #[inline(always)]
    fn is_simd_negative(&self) -> M64x4Avx {
        M64x4Avx::of(self.lanes().is_simd_negative())
    }
}

// ---- the values: the field's functions (off the hot path lane by lane, as F64x4) ----------

macro_rules! via_lanes {
    ($($name:ident),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name(self) -> Self {
                Self::of(self.lanes().$name())
            }
        )*
    };
}

impl SimdComplexField for F64x4Avx {
    type SimdRealField = Self;

    via_lanes!(
        simd_floor,
        simd_ceil,
        simd_round,
        simd_trunc,
        simd_fract,
        simd_recip,
        simd_sin,
        simd_cos,
        simd_tan,
        simd_asin,
        simd_acos,
        simd_atan,
        simd_sinh,
        simd_cosh,
        simd_tanh,
        simd_asinh,
        simd_acosh,
        simd_atanh,
        simd_log2,
        simd_log10,
        simd_ln,
        simd_ln_1p,
        simd_exp,
        simd_exp2,
        simd_exp_m1,
        simd_cbrt,
        simd_argument,
    );

    /// Correctly rounded, as [`f64::sqrt`].
    #[inline(always)]
    fn simd_sqrt(self) -> Self {
        Self(unsafe { _mm256_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn from_simd_real(re: Self) -> Self {
        re
    }
    #[inline(always)]
    fn simd_real(self) -> Self {
        self
    }
    #[inline(always)]
    fn simd_imaginary(self) -> Self {
        Self::zero()
    }
    #[inline(always)]
    fn simd_modulus(self) -> Self {
        SimdSigned::simd_abs(&self)
    }
    #[inline(always)]
    fn simd_modulus_squared(self) -> Self {
        self * self
    }
    #[inline(always)]
    fn simd_norm1(self) -> Self {
        SimdSigned::simd_abs(&self)
    }
    #[inline(always)]
    fn simd_scale(self, factor: Self) -> Self {
        self * factor
    }
    #[inline(always)]
    fn simd_unscale(self, factor: Self) -> Self {
        self / factor
    }
    /// Fused lane by lane, as `f64`'s (never called by the kernel).
    #[inline(always)]
    fn simd_mul_add(self, a: Self, b: Self) -> Self {
        Self::of(self.lanes().simd_mul_add(a.lanes(), b.lanes()))
    }
    #[inline(always)]
    fn simd_abs(self) -> Self {
        SimdSigned::simd_abs(&self)
    }
    #[inline(always)]
    fn simd_hypot(self, other: Self) -> Self {
        Self::of(self.lanes().simd_hypot(other.lanes()))
    }
    #[inline(always)]
    fn simd_conjugate(self) -> Self {
        self
    }
    #[inline(always)]
    fn simd_sin_cos(self) -> (Self, Self) {
        (self.simd_sin(), self.simd_cos())
    }
    #[inline(always)]
    fn simd_log(self, base: Self) -> Self {
        Self::of(self.lanes().simd_log(base.lanes()))
    }
    #[inline(always)]
    fn simd_powi(self, n: i32) -> Self {
        Self::of(self.lanes().simd_powi(n))
    }
    #[inline(always)]
    fn simd_powf(self, n: Self) -> Self {
        Self::of(self.lanes().simd_powf(n.lanes()))
    }
    #[inline(always)]
    fn simd_powc(self, n: Self) -> Self {
        Self::of(self.lanes().simd_powc(n.lanes()))
    }
    #[inline(always)]
    fn simd_horizontal_sum(self) -> f64 {
        self.lanes().simd_horizontal_sum()
    }
    #[inline(always)]
    fn simd_horizontal_product(self) -> f64 {
        self.lanes().simd_horizontal_product()
    }
}

macro_rules! consts_via_lanes {
    ($($name:ident),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name() -> Self {
                Self::of(F64x4::$name())
            }
        )*
    };
}

impl SimdRealField for F64x4Avx {
    #[inline(always)]
    fn simd_copysign(self, sign: Self) -> Self {
        Self::of(self.lanes().simd_copysign(sign.lanes()))
    }
    #[inline(always)]
    fn simd_atan2(self, other: Self) -> Self {
        Self::of(self.lanes().simd_atan2(other.lanes()))
    }
    consts_via_lanes!(
        simd_default_epsilon,
        simd_pi,
        simd_two_pi,
        simd_frac_pi_2,
        simd_frac_pi_3,
        simd_frac_pi_4,
        simd_frac_pi_6,
        simd_frac_pi_8,
        simd_frac_1_pi,
        simd_frac_2_pi,
        simd_frac_2_sqrt_pi,
        simd_e,
        simd_log2_e,
        simd_log10_e,
        simd_ln_2,
        simd_ln_10,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::SplitMix64;

    /// Every hot operation of [`F64x4Avx`] against [`F64x4`] (lane by lane in f64), bit for
    /// bit, over random values mixed with the special ones (±0, ±inf, NaN, subnormals).
    #[target_feature(enable = "avx2")]
    fn avx_ops_match_the_array_type() {
        let mut rng = SplitMix64::new(7);
        let special = [0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 5e-324, -1.0, 1.0];
        let mut value = move || {
            let u = rng.uniform();
            if u < 0.3 { special[((u / 0.3) * special.len() as f64) as usize % special.len()] } else { (u - 0.65) * 1e3 }
        };
        let bits = |x: F64x4| x.0.map(f64::to_bits);
        for _ in 0..20_000 {
            let (a, b) = (F64x4(std::array::from_fn(|_| value())), F64x4(std::array::from_fn(|_| value())));
            let (x, y) = (F64x4Avx::of(a), F64x4Avx::of(b));
            let same = |p: F64x4Avx, q: F64x4| assert_eq!(bits(p.lanes()), bits(q), "{a:?} {b:?}");
            same(x + y, a + b);
            same(x - y, a - b);
            same(x * y, a * b);
            same(x / y, a / b);
            same(-x, -a);
            same(x.simd_sqrt(), a.simd_sqrt());
            same(SimdSigned::simd_abs(&x), SimdSigned::simd_abs(&a));
            same(x.simd_max(y), a.simd_max(b));
            same(x.simd_min(y), a.simd_min(b));
            let masks = [
                (x.simd_gt(y), a.simd_gt(b)),
                (x.simd_lt(y), a.simd_lt(b)),
                (x.simd_ge(y), a.simd_ge(b)),
                (x.simd_le(y), a.simd_le(b)),
                (x.simd_eq(y), a.simd_eq(b)),
                (x.simd_ne(y), a.simd_ne(b)),
            ];
            for (m, n) in masks {
                assert_eq!(m.words(), n, "{a:?} {b:?}");
                assert_eq!((m.bitmask(), m.any(), m.all()), (n.bitmask(), n.any(), n.all()));
                assert_eq!((!m).words(), !n);
                same(x.select(m, y), a.select(n, b));
            }
            let (m, n) = (masks[0].0 & masks[4].0 | masks[1].0, masks[0].1 & masks[4].1 | masks[1].1);
            assert_eq!(m.words(), n);
        }
    }

    #[test]
    fn the_avx_type_gives_the_array_types_bits() {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            unsafe { avx_ops_match_the_array_type() };
        } else {
            eprintln!("no AVX2 on this CPU: the AVX lane type is not tested here");
        }
    }
}
