//! The lane type of the lockstep batch stepper ([`crate::lanes`]): four `f64` in a 32-byte
//! array, every operation written lane by lane in plain Rust and forced inline.
//!
//! Why our own type and not the `wide` crate's `f64x4` (simba's `WideF64x4`): `wide` picks its
//! instructions when it is compiled (`cfg(target_feature)`), so in the portable build every
//! operation is two 128-bit SSE2 halves, even inside a `#[target_feature(enable = "avx2")]`
//! copy of the group step. Written as four scalar operations and inlined into that copy, the
//! same source becomes one 256-bit AVX instruction per operation there (LLVM's SLP vectoriser
//! packs the four lanes), and two SSE2 halves in the baseline copy: the instruction set is
//! chosen at run time, as the plain step's AVX2 copy already does (`step::uses_avx2`).
//!
//! Masks are four 64-bit words, all ones (true) or all zeros (false), as the compare
//! instructions make them, so a select is a bitwise blend and [`SimdBool::bitmask`] the sign
//! bits (simba's `AutoF64x4` keeps `bool` arrays, converted at every select; measured slower).
//!
//! Every lane does exactly the IEEE operation of `f64` (no fused multiply-add, `max` and `min`
//! are `f64::max` / `f64::min`), so the lanes stay bit-identical to the single mill's step.
//! Only what the contact law, the contact geometry, the ball update and the ledger use is on the
//! hot path; the rest of simba's trait surface (transcendental functions and constants) is
//! there because `SimdRealField` asks for it, lane by lane in `f64`.

#[cfg(target_arch = "x86_64")]
pub mod avx;

use num_traits::{Num, One, Zero};
use simba::scalar::{Field, SubsetOf};
use simba::simd::{PrimitiveSimdValue, SimdBool, SimdComplexField, SimdPartialOrd, SimdRealField, SimdSigned, SimdValue};
use std::ops::{Add, AddAssign, BitAnd, BitOr, BitXor, Div, DivAssign, Mul, MulAssign, Neg, Not, Rem, RemAssign, Sub, SubAssign};

/// Four `f64` lanes (lane k: mill k of a group).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub struct F64x4(pub [f64; 4]);

/// Four lane masks: each word all ones (true) or zero (false).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct M64x4(pub [u64; 4]);

/// All ones for `true`, zero for `false` (what a compare instruction gives per lane).
#[inline(always)]
fn word(b: bool) -> u64 {
    (b as u64).wrapping_neg()
}

impl F64x4 {
    /// The four lanes as an array.
    #[inline(always)]
    pub fn into_arr(self) -> [f64; 4] {
        self.0
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let a = self.0;
        Self([f(a[0]), f(a[1]), f(a[2]), f(a[3])])
    }

    #[inline(always)]
    fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let (a, b) = (self.0, other.0);
        Self([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
    }

    #[inline(always)]
    fn test(self, other: Self, f: impl Fn(f64, f64) -> bool) -> M64x4 {
        let (a, b) = (self.0, other.0);
        M64x4([word(f(a[0], b[0])), word(f(a[1], b[1])), word(f(a[2], b[2])), word(f(a[3], b[3]))])
    }

    #[inline(always)]
    fn fold(self, f: impl Fn(f64, f64) -> f64) -> f64 {
        let a = self.0;
        f(f(f(a[0], a[1]), a[2]), a[3])
    }
}

impl From<[f64; 4]> for F64x4 {
    #[inline(always)]
    fn from(a: [f64; 4]) -> Self {
        Self(a)
    }
}

impl From<F64x4> for [f64; 4] {
    #[inline(always)]
    fn from(a: F64x4) -> Self {
        a.0
    }
}

impl From<[bool; 4]> for M64x4 {
    #[inline(always)]
    fn from(a: [bool; 4]) -> Self {
        Self(a.map(word))
    }
}

// ---- the masks -------------------------------------------------------------------------------

macro_rules! mask_op {
    ($Trait:ident, $method:ident, $op:tt) => {
        impl $Trait for M64x4 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                let (a, b) = (self.0, rhs.0);
                Self([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}
mask_op!(BitAnd, bitand, &);
mask_op!(BitOr, bitor, |);
mask_op!(BitXor, bitxor, ^);

impl Not for M64x4 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Self(self.0.map(|m| !m))
    }
}

impl SimdValue for M64x4 {
    const LANES: usize = 4;
    type Element = bool;
    type SimdBool = Self;

    #[inline(always)]
    fn splat(val: bool) -> Self {
        Self([word(val); 4])
    }
    #[inline(always)]
    fn extract(&self, i: usize) -> bool {
        self.0[i] != 0
    }
    #[inline(always)]
    unsafe fn extract_unchecked(&self, i: usize) -> bool {
        // SAFETY: the caller guarantees i < 4.
        unsafe { *self.0.get_unchecked(i) != 0 }
    }
    #[inline(always)]
    fn replace(&mut self, i: usize, val: bool) {
        self.0[i] = word(val);
    }
    #[inline(always)]
    unsafe fn replace_unchecked(&mut self, i: usize, val: bool) {
        // SAFETY: the caller guarantees i < 4.
        unsafe { *self.0.get_unchecked_mut(i) = word(val) }
    }
    #[inline(always)]
    fn select(self, cond: Self, other: Self) -> Self {
        (self & cond) | (other & !cond)
    }
}

impl PrimitiveSimdValue for M64x4 {}

impl SimdBool for M64x4 {
    #[inline(always)]
    fn bitmask(self) -> u64 {
        let m = self.0;
        (m[0] >> 63) | ((m[1] >> 63) << 1) | ((m[2] >> 63) << 2) | ((m[3] >> 63) << 3)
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
        let m = self.0;
        (m[0] & m[1] & m[2] & m[3]) != 0
    }
    #[inline(always)]
    fn any(self) -> bool {
        let m = self.0;
        (m[0] | m[1] | m[2] | m[3]) != 0
    }
    #[inline(always)]
    fn none(self) -> bool {
        !self.any()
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
    ($Trait:ident, $method:ident, $Assign:ident, $assign:ident, $op:tt) => {
        impl $Trait for F64x4 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                self.zip(rhs, |a, b| a $op b)
            }
        }
        impl $Assign for F64x4 {
            #[inline(always)]
            fn $assign(&mut self, rhs: Self) {
                *self = self.zip(rhs, |a, b| a $op b);
            }
        }
    };
}
value_op!(Add, add, AddAssign, add_assign, +);
value_op!(Sub, sub, SubAssign, sub_assign, -);
value_op!(Mul, mul, MulAssign, mul_assign, *);
value_op!(Div, div, DivAssign, div_assign, /);
value_op!(Rem, rem, RemAssign, rem_assign, %);

impl Neg for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

impl PartialEq for F64x4 {
    #[inline(always)]
    fn eq(&self, other: &Self) -> bool {
        self.0 == other.0
    }
}

impl Zero for F64x4 {
    #[inline(always)]
    fn zero() -> Self {
        Self([0.0; 4])
    }
    #[inline(always)]
    fn is_zero(&self) -> bool {
        self.0.iter().all(|&a| a == 0.0)
    }
}

impl One for F64x4 {
    #[inline(always)]
    fn one() -> Self {
        Self([1.0; 4])
    }
}

impl Num for F64x4 {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::splat)
    }
}

impl Field for F64x4 {}

impl SimdValue for F64x4 {
    const LANES: usize = 4;
    type Element = f64;
    type SimdBool = M64x4;

    #[inline(always)]
    fn splat(val: f64) -> Self {
        Self([val; 4])
    }
    #[inline(always)]
    fn extract(&self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    unsafe fn extract_unchecked(&self, i: usize) -> f64 {
        // SAFETY: the caller guarantees i < 4.
        unsafe { *self.0.get_unchecked(i) }
    }
    #[inline(always)]
    fn replace(&mut self, i: usize, val: f64) {
        self.0[i] = val;
    }
    #[inline(always)]
    unsafe fn replace_unchecked(&mut self, i: usize, val: f64) {
        // SAFETY: the caller guarantees i < 4.
        unsafe { *self.0.get_unchecked_mut(i) = val }
    }
    /// `self` where `cond`, else `other`: a bitwise blend, so every bit (a -0.0, a NaN's
    /// payload) is the chosen lane's own.
    #[inline(always)]
    fn select(self, cond: M64x4, other: Self) -> Self {
        let (a, b, m) = (self.0, other.0, cond.0);
        let pick = |k: usize| f64::from_bits((a[k].to_bits() & m[k]) | (b[k].to_bits() & !m[k]));
        Self([pick(0), pick(1), pick(2), pick(3)])
    }
}

impl PrimitiveSimdValue for F64x4 {}

impl SubsetOf<F64x4> for F64x4 {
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

impl SubsetOf<F64x4> for f64 {
    #[inline(always)]
    fn to_superset(&self) -> F64x4 {
        F64x4::splat(*self)
    }
    #[inline(always)]
    fn from_superset_unchecked(element: &F64x4) -> Self {
        element.0[0]
    }
    #[inline(always)]
    fn is_in_subset(element: &F64x4) -> bool {
        element.0.iter().all(|&a| a.to_bits() == element.0[0].to_bits())
    }
}

impl SubsetOf<F64x4> for f32 {
    #[inline(always)]
    fn to_superset(&self) -> F64x4 {
        F64x4::splat(*self as f64)
    }
    #[inline(always)]
    fn from_superset_unchecked(element: &F64x4) -> Self {
        element.0[0] as f32
    }
    #[inline(always)]
    fn is_in_subset(element: &F64x4) -> bool {
        <f64 as SubsetOf<F64x4>>::is_in_subset(element) && (element.0[0] as f32) as f64 == element.0[0]
    }
}

// ---- the values: order and sign --------------------------------------------------------------

impl SimdPartialOrd for F64x4 {
    #[inline(always)]
    fn simd_gt(self, other: Self) -> M64x4 {
        self.test(other, |a, b| a > b)
    }
    #[inline(always)]
    fn simd_lt(self, other: Self) -> M64x4 {
        self.test(other, |a, b| a < b)
    }
    #[inline(always)]
    fn simd_ge(self, other: Self) -> M64x4 {
        self.test(other, |a, b| a >= b)
    }
    #[inline(always)]
    fn simd_le(self, other: Self) -> M64x4 {
        self.test(other, |a, b| a <= b)
    }
    #[inline(always)]
    fn simd_eq(self, other: Self) -> M64x4 {
        self.test(other, |a, b| a == b)
    }
    #[inline(always)]
    fn simd_ne(self, other: Self) -> M64x4 {
        self.test(other, |a, b| a != b)
    }
    /// [`f64::max`] lane by lane (as the f64 path's `simd_max`).
    #[inline(always)]
    fn simd_max(self, other: Self) -> Self {
        self.zip(other, f64::max)
    }
    /// [`f64::min`] lane by lane (as the f64 path's `simd_min`).
    #[inline(always)]
    fn simd_min(self, other: Self) -> Self {
        self.zip(other, f64::min)
    }
    #[inline(always)]
    fn simd_clamp(self, min: Self, max: Self) -> Self {
        self.simd_max(min).simd_min(max)
    }
    #[inline(always)]
    fn simd_horizontal_min(self) -> f64 {
        self.fold(f64::min)
    }
    #[inline(always)]
    fn simd_horizontal_max(self) -> f64 {
        self.fold(f64::max)
    }
}

impl SimdSigned for F64x4 {
    #[inline(always)]
    fn simd_abs(&self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    fn simd_abs_sub(&self, other: &Self) -> Self {
        self.zip(*other, |a, b| if a <= b { 0.0 } else { a - b })
    }
    #[inline(always)]
    fn simd_signum(&self) -> Self {
        self.map(|a| <f64 as num_traits::Signed>::signum(&a))
    }
    #[inline(always)]
    fn is_simd_positive(&self) -> M64x4 {
        self.test(*self, |a, _| <f64 as num_traits::Signed>::is_positive(&a))
    }
    #[inline(always)]
    fn is_simd_negative(&self) -> M64x4 {
        self.test(*self, |a, _| <f64 as num_traits::Signed>::is_negative(&a))
    }
}

// ---- the values: the field's functions -------------------------------------------------------

/// Functions of one argument, lane by lane in `f64`.
macro_rules! lane_fns {
    ($($name:ident => $f:expr),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name(self) -> Self {
                self.map($f)
            }
        )*
    };
}

impl SimdComplexField for F64x4 {
    type SimdRealField = Self;

    lane_fns!(
        simd_floor => f64::floor,
        simd_ceil => f64::ceil,
        simd_round => f64::round,
        simd_trunc => f64::trunc,
        simd_fract => f64::fract,
        simd_recip => f64::recip,
        simd_sin => f64::sin,
        simd_cos => f64::cos,
        simd_tan => f64::tan,
        simd_asin => f64::asin,
        simd_acos => f64::acos,
        simd_atan => f64::atan,
        simd_sinh => f64::sinh,
        simd_cosh => f64::cosh,
        simd_tanh => f64::tanh,
        simd_asinh => f64::asinh,
        simd_acosh => f64::acosh,
        simd_atanh => f64::atanh,
        simd_log2 => f64::log2,
        simd_log10 => f64::log10,
        simd_ln => f64::ln,
        simd_ln_1p => f64::ln_1p,
        simd_sqrt => f64::sqrt,
        simd_exp => f64::exp,
        simd_exp2 => f64::exp2,
        simd_exp_m1 => f64::exp_m1,
        simd_cbrt => f64::cbrt,
    );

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
        self.simd_abs()
    }
    #[inline(always)]
    fn simd_modulus_squared(self) -> Self {
        self * self
    }
    #[inline(always)]
    fn simd_argument(self) -> Self {
        self.map(|a| if a >= 0.0 { 0.0 } else { std::f64::consts::PI })
    }
    #[inline(always)]
    fn simd_norm1(self) -> Self {
        self.simd_abs()
    }
    #[inline(always)]
    fn simd_scale(self, factor: Self) -> Self {
        self * factor
    }
    #[inline(always)]
    fn simd_unscale(self, factor: Self) -> Self {
        self / factor
    }
    /// Fused, as `f64`'s `simd_mul_add` is (the kernel never calls it: results must not depend
    /// on whether a multiply-add is fused).
    #[inline(always)]
    fn simd_mul_add(self, a: Self, b: Self) -> Self {
        let (x, y, z) = (self.0, a.0, b.0);
        Self([x[0].mul_add(y[0], z[0]), x[1].mul_add(y[1], z[1]), x[2].mul_add(y[2], z[2]), x[3].mul_add(y[3], z[3])])
    }
    #[inline(always)]
    fn simd_abs(self) -> Self {
        SimdSigned::simd_abs(&self)
    }
    #[inline(always)]
    fn simd_hypot(self, other: Self) -> Self {
        self.zip(other, f64::hypot)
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
        self.zip(base, f64::log)
    }
    #[inline(always)]
    fn simd_powi(self, n: i32) -> Self {
        self.map(|a| a.powi(n))
    }
    #[inline(always)]
    fn simd_powf(self, n: Self) -> Self {
        self.zip(n, f64::powf)
    }
    #[inline(always)]
    fn simd_powc(self, n: Self) -> Self {
        self.zip(n, f64::powf)
    }
    #[inline(always)]
    fn simd_horizontal_sum(self) -> f64 {
        self.fold(|a, b| a + b)
    }
    #[inline(always)]
    fn simd_horizontal_product(self) -> f64 {
        self.fold(|a, b| a * b)
    }
}

/// Constants, the same in every lane.
macro_rules! lane_consts {
    ($($name:ident => $c:expr),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name() -> Self {
                Self::splat($c)
            }
        )*
    };
}

impl SimdRealField for F64x4 {
    #[inline(always)]
    fn simd_copysign(self, sign: Self) -> Self {
        self.zip(sign, f64::copysign)
    }
    #[inline(always)]
    fn simd_atan2(self, other: Self) -> Self {
        self.zip(other, f64::atan2)
    }

    lane_consts!(
        simd_default_epsilon => f64::EPSILON,
        simd_pi => std::f64::consts::PI,
        simd_two_pi => std::f64::consts::TAU,
        simd_frac_pi_2 => std::f64::consts::FRAC_PI_2,
        simd_frac_pi_3 => std::f64::consts::FRAC_PI_3,
        simd_frac_pi_4 => std::f64::consts::FRAC_PI_4,
        simd_frac_pi_6 => std::f64::consts::FRAC_PI_6,
        simd_frac_pi_8 => std::f64::consts::FRAC_PI_8,
        simd_frac_1_pi => std::f64::consts::FRAC_1_PI,
        simd_frac_2_pi => std::f64::consts::FRAC_2_PI,
        simd_frac_2_sqrt_pi => std::f64::consts::FRAC_2_SQRT_PI,
        simd_e => std::f64::consts::E,
        simd_log2_e => std::f64::consts::LOG2_E,
        simd_log10_e => std::f64::consts::LOG10_E,
        simd_ln_2 => std::f64::consts::LN_2,
        simd_ln_10 => std::f64::consts::LN_10,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_select_every_bit_of_the_chosen_lane() {
        let a = F64x4([-0.0, 1.0, f64::NAN, 3.0]);
        let b = F64x4([0.0, -1.0, 2.0, f64::INFINITY]);
        let m = M64x4::from([true, false, true, false]);
        let s = a.select(m, b);
        let bits = |x: F64x4| x.0.map(f64::to_bits);
        assert_eq!(bits(s), [(-0.0f64).to_bits(), (-1.0f64).to_bits(), f64::NAN.to_bits(), f64::INFINITY.to_bits()]);
        assert_eq!(m.bitmask(), 0b0101);
        assert!(m.any() && !m.all() && !m.none());
        assert!((!m).any() && (m | !m).all() && (m & !m).none());
    }

    #[test]
    fn compares_are_ieee_and_a_nan_compares_false() {
        let a = F64x4([1.0, f64::NAN, -0.0, 2.0]);
        let b = F64x4([1.0, 1.0, 0.0, 1.0]);
        assert_eq!(a.simd_ge(b).bitmask(), 0b1101);
        assert_eq!(a.simd_lt(b).bitmask(), 0b0000);
        assert_eq!(a.simd_eq(b).bitmask(), 0b0101);
        assert_eq!(a.simd_ne(b).bitmask(), 0b1010);
        // f64::max's rules per lane: a NaN loses to a number.
        assert_eq!(a.simd_max(b).0, [1.0, 1.0, 0.0f64.max(-0.0), 2.0]);
    }
}
