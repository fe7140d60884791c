//! The ball update: body forces (air drag, charge damping, the settle's spin drag), PFC local
//! damping, the leapfrog kick and drift, in cache-sized blocks over flat components, and each
//! ball's energy terms (over f64, and over lanes for `crate::lanes`). Every path of the step
//! calls this one update.

use super::StepParams;
use super::sums::{BallTerms, add3_where};
use crate::contact::{Lane, Law, splat};
use crate::integrator::local_damping_component;
use crate::kinematics::BowlFrame;
use nalgebra::Vector3;
use simba::simd::SimdBool;

/// Scratch of the ball update (one block of balls), reused from step to step.
#[derive(Clone, Debug, Default)]
pub(crate) struct BodyScratch<T: Lane = f64> {
    /// Local damping force and torque of each ball this step.
    f_local: Vec<Vector3<T>>,
    q_local: Vec<Vector3<T>>,
    /// Air drag and charge damping forces, and the medium's velocity at each ball (used only
    /// when those body forces are on).
    drag: Vec<Vector3<T>>,
    charge: Vec<Vector3<T>>,
    medium: Vec<Vector3<T>>,
}

impl<T: Lane> BodyScratch<T> {
    pub(crate) fn heap_bytes(&self) -> usize {
        let b = [&self.f_local, &self.q_local, &self.drag, &self.charge, &self.medium];
        b.iter().map(|v| v.capacity()).sum::<usize>() * std::mem::size_of::<Vector3<T>>()
    }
}

/// The x, y, z components of a slice of vectors as one flat slice.
#[inline(always)]
fn components<T: Lane>(v: &[Vector3<T>]) -> &[T] {
    // SAFETY: Vector3<T> is a #[repr(C)] matrix over a #[repr(transparent)] [[T; 3]; 1]: three
    // T in a row, without padding, at T's alignment (what bytemuck::cast_slice checks for f64).
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<T>(), 3 * v.len()) }
}

#[inline(always)]
fn components_mut<T: Lane>(v: &mut [Vector3<T>]) -> &mut [T] {
    // SAFETY: as in `components`; the borrow of `v` is carried over.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<T>(), 3 * v.len()) }
}

/// Local damping and the leapfrog kick of one component, over flat components, which the
/// compiler vectorises: v_{n+1/2} = v_{n-1/2} + (f + f_local) dt / m ([`local_damping_component`],
/// the operations of [`crate::integrator::kick`] in its order).
#[inline(always)]
fn kick_components<T: Lane>(f: &[T], v: &mut [T], v_mid: &mut [T], f_local: &mut [T], scale: T, alpha: T) {
    // Equal lengths made plain to the compiler: no bounds checks, one vectorised loop.
    let n = f.len();
    let (v, v_mid, f_local) = (&mut v[..n], &mut v_mid[..n], &mut f_local[..n]);
    let half = splat::<T>(0.5);
    for c in 0..n {
        let damping = local_damping_component(f[c], v[c], alpha);
        let v_new = v[c] + (f[c] + damping) * scale;
        f_local[c] = damping;
        v_mid[c] = (v[c] + v_new) * half;
        v[c] = v_new;
    }
}

/// Balls per block of the update: a block's vectors stay in the L1 cache through all of its
/// passes (with the whole charge in one block, large charges would stream every array from
/// memory once per pass).
const BLOCK: usize = 64;

/// The per-ball slices of a run of balls: contact force and torque sums (weight included; the
/// update adds the body forces), state, mid-step velocities and the energy terms it writes.
pub(crate) struct BallRun<'a, T: Lane = f64> {
    pub force: &'a mut [Vector3<T>],
    pub torque: &'a mut [Vector3<T>],
    pub x: &'a mut [Vector3<T>],
    pub v: &'a mut [Vector3<T>],
    pub w: &'a mut [Vector3<T>],
    pub v_mid: &'a mut [Vector3<T>],
    pub w_mid: &'a mut [Vector3<T>],
    pub terms: &'a mut [BallTerms<T>],
}

/// What the ball update needs of the step's settings (`T` = f64, or one mill per lane).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BodyParams<T: Lane = f64> {
    pub dt: T,
    /// m g [N], for gravity's work.
    pub weight: T,
    /// PFC local damping alpha.
    pub alpha: T,
    /// dt / m and dt / I.
    pub kick_v: T,
    pub kick_w: T,
    /// Drag on the spins, rate x inertia [N m s] (settle only), and whether any lane has it.
    pub spin_drag: T,
    pub has_spin_drag: bool,
    /// Air drag factor and charge damping rate x mass, the lanes that have either
    /// (`body_forces`; for f64 a bool), and whether any lane has them.
    pub drag_factor: T,
    pub charge_rate: T,
    pub body_forces: T::SimdBool,
    pub has_body_forces: bool,
    pub bowl: BowlFrame<T>,
}

impl BodyParams {
    /// The ball update's settings of one mill's step.
    #[inline(always)]
    pub(crate) fn of<L: Law>(p: &StepParams<L>) -> Self {
        Self {
            dt: p.dt,
            weight: p.mass * p.gravity,
            alpha: p.alpha,
            kick_v: (1.0 / p.mass) * p.dt,
            kick_w: (1.0 / p.inertia) * p.dt,
            spin_drag: p.drag_rate * p.inertia,
            has_spin_drag: p.drag_rate > 0.0,
            drag_factor: p.drag_factor,
            charge_rate: p.charge_rate,
            body_forces: p.has_body_forces(),
            has_body_forces: p.has_body_forces(),
            bowl: p.bowl.frame(),
        }
    }
}

/// The ball update, the one every step calls (serially over all balls, on the pool over chunks
/// of balls, over the lanes of a batch): body forces, local damping, kick and drift, in blocks of
/// [`BLOCK`] balls in ball order, each ball's energy terms written to `terms` (summed by
/// [`add_ball_terms`]). Returns the first ball (index in the run) whose velocity or spin is not
/// finite (in some lane).
#[inline(always)]
pub(crate) fn advance_balls<T: Lane>(p: &BodyParams<T>, run: BallRun<'_, T>, scratch: &mut BodyScratch<T>) -> Result<(), usize> {
    let BallRun { force, torque, x, v, w, v_mid, w_mid, terms } = run;
    let n = x.len();
    let block_len = n.min(BLOCK);
    for buffer in [&mut scratch.f_local, &mut scratch.q_local] {
        buffer.resize(block_len, Vector3::zeros());
    }
    if p.has_body_forces {
        for buffer in [&mut scratch.drag, &mut scratch.charge, &mut scratch.medium] {
            buffer.resize(block_len, Vector3::zeros());
        }
    }
    for start in (0..n).step_by(BLOCK) {
        let r = start..(start + BLOCK).min(n);
        let block = BallRun {
            force: &mut force[r.clone()],
            torque: &mut torque[r.clone()],
            x: &mut x[r.clone()],
            v: &mut v[r.clone()],
            w: &mut w[r.clone()],
            v_mid: &mut v_mid[r.clone()],
            w_mid: &mut w_mid[r.clone()],
            terms: &mut terms[r.clone()],
        };
        advance_block(p, block, scratch).map_err(|k| start + k)?;
    }
    Ok(())
}

/// One block: body forces per ball, then local damping, kick and drift over the flat
/// components of the block, then the per-ball energy terms. In lanes the body forces are
/// added in the lanes that have them only (a select: the others' sums keep their bits, as a
/// mill without body forces does not touch them), and so are their energy terms
/// ([`add_ball_energy`]).
#[inline(always)]
fn advance_block<T: Lane>(p: &BodyParams<T>, b: BallRun<'_, T>, scratch: &mut BodyScratch<T>) -> Result<(), usize> {
    let BallRun { force, torque, x, v, w, v_mid, w_mid, terms } = b;
    let n = x.len();
    let body_forces = p.has_body_forces;
    let f_local = &mut scratch.f_local[..n];
    let q_local = &mut scratch.q_local[..n];
    if body_forces {
        let (drag, charge, medium) = (&mut scratch.drag[..n], &mut scratch.charge[..n], &mut scratch.medium[..n]);
        for i in 0..n {
            medium[i] = p.bowl.point_velocity(&x[i]);
            let u = v[i] - medium[i];
            drag[i] = u * (-p.drag_factor * u.norm());
            charge[i] = u * (-p.charge_rate);
            add3_where(&mut force[i], p.body_forces, &(drag[i] + charge[i]));
        }
    }
    if p.has_spin_drag {
        let rate = p.spin_drag;
        for (q, &w) in components_mut(torque).iter_mut().zip(components(w)) {
            *q -= w * rate;
        }
    }
    kick_components(components(force), components_mut(v), components_mut(v_mid), components_mut(f_local), p.kick_v, p.alpha);
    kick_components(components(torque), components_mut(w), components_mut(w_mid), components_mut(q_local), p.kick_w, p.alpha);
    let (xc, vc) = (components_mut(x), components(v));
    let vc = &vc[..xc.len()];
    for c in 0..xc.len() {
        xc[c] += vc[c] * p.dt;
    }
    let infinity = splat::<T>(f64::INFINITY);
    for i in 0..n {
        let speed2 = v[i].norm_squared();
        // |s| < infinity is s.is_finite(), lane by lane.
        if !(speed2 + w[i].norm_squared()).simd_abs().simd_lt(infinity).all() {
            return Err(i);
        }
        let (vm, wm) = (v_mid[i], w_mid[i]);
        let zero = T::zero();
        let mut term = BallTerms {
            gravity: p.weight * vm.z * p.dt,
            local: (f_local[i].dot(&vm) + q_local[i].dot(&wm)) * p.dt,
            speed2,
            drag: zero,
            charge: zero,
            body_work: zero,
        };
        if body_forces {
            let relative = vm - scratch.medium[i];
            term.drag = scratch.drag[i].dot(&relative) * p.dt;
            term.charge = scratch.charge[i].dot(&relative) * p.dt;
            term.body_work = (scratch.drag[i] + scratch.charge[i]).dot(&scratch.medium[i]) * p.dt;
        }
        terms[i] = term;
    }
    Ok(())
}
