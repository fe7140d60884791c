//! The ball update and the scatters, against closed forms and lane by lane against f64.

use super::*;
use crate::config::DashpotMode;
use crate::kinematics::BowlFrame;

const G: f64 = 9.81;
const M: f64 = 2.0;
const DT: f64 = 1e-3;

fn params(alpha: f64, charge_rate: f64) -> StepParams {
    let law = LinearContactLaw::new(1e6, 1e6, 1e6, 1e6, 0.3, 0.0, 0.0, M, DashpotMode::Full);
    let still = BowlState { centre: Vec3::zeros(), velocity: Vec3::zeros(), spin: 0.0, angle: 0.0, disc_angle: 0.0 };
    StepParams {
        dt: DT,
        t: 0.0,
        bowl: still,
        geometry: Bowl { radius: 1.0, height: 1.0 },
        radius: 0.01,
        mass: M,
        inertia: 1e-4,
        max_overlap: 0.005,
        rolling_friction: 0.0,
        laws: PairLaws { ball_ball: law, ball_wall: law, ball_lid: law },
        gravity: G,
        alpha,
        drag_rate: 0.0,
        drag_factor: 0.0,
        charge_rate,
    }
}

/// Balls under their weight only, updated by `advance_balls`; returns (x, v, terms).
fn update<L: Law>(p: &StepParams<L>, x0: &[Vec3], v0: &[Vec3]) -> (Vec<Vec3>, Vec<Vec3>, Vec<BallTerms>, Result<(), usize>) {
    let n = x0.len();
    let (mut x, mut v, mut w) = (x0.to_vec(), v0.to_vec(), vec![Vec3::zeros(); n]);
    let mut force = vec![Vec3::new(0.0, 0.0, -M * G); n];
    let mut torque = vec![Vec3::zeros(); n];
    let (mut v_mid, mut w_mid, mut terms) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n], vec![BallTerms::default(); n]);
    let run = BallRun {
        force: &mut force,
        torque: &mut torque,
        x: &mut x,
        v: &mut v,
        w: &mut w,
        v_mid: &mut v_mid,
        w_mid: &mut w_mid,
        terms: &mut terms,
    };
    let out = advance_balls(&BodyParams::of(p), run, &mut BodyScratch::default());
    (x, v, terms, out)
}

#[test]
fn a_rising_ball_is_kicked_damped_and_its_energy_booked() {
    // Weight -m g along z, v_z > 0: local damping adds -alpha m g, so v_z drops by
    // (1 + alpha) g dt; x and y components carry no force and keep their speed.
    let alpha = 0.4;
    let p = params(alpha, 0.0);
    let (x, v, terms, out) = update(&p, &[Vec3::new(0.1, 0.2, 0.3)], &[Vec3::new(1.0, -2.0, 3.0)]);
    out.unwrap();
    let vz = 3.0 - (1.0 + alpha) * G * DT;
    assert!((v[0] - Vec3::new(1.0, -2.0, vz)).norm() < 1e-15);
    assert!((x[0] - (Vec3::new(0.1, 0.2, 0.3) + v[0] * DT)).norm() < 1e-15);
    let vm_z = 0.5 * (3.0 + vz);
    let mut sums = StepSums::default();
    add_ball_terms(&p, &terms, &mut sums);
    // Gravity does -m g v_z dt on a rising ball; damping takes alpha m g v_z dt.
    assert!((sums.energy[Term::GravityWork] + M * G * vm_z * DT).abs() < 1e-15);
    assert!((sums.energy[Term::LocalDamping] - alpha * M * G * vm_z * DT).abs() < 1e-15);
    assert!((sums.max_speed - v[0].norm()).abs() < 1e-15);
}

#[test]
fn charge_damping_in_a_still_bowl_is_a_linear_drag() {
    // F = -rate v on top of the weight; it dissipates rate v_mid . v_mid dt.
    let rate = 0.5;
    let p = params(0.0, rate);
    let v0 = Vec3::new(2.0, 0.0, -1.0);
    let (_, v, terms, out) = update(&p, &[Vec3::new(0.0, 0.0, 0.5)], &[v0]);
    out.unwrap();
    let expected = v0 + (Vec3::new(0.0, 0.0, -M * G) - v0 * rate) * (DT / M);
    assert!((v[0] - expected).norm() < 1e-14);
    let vm = 0.5 * (v0 + v[0]);
    let mut sums = StepSums::default();
    add_ball_terms(&p, &terms, &mut sums);
    assert!((sums.energy[Term::ChargeDamping] - rate * vm.dot(&v0) * DT).abs() < 1e-15);
    // The bowl is at rest: the charge's drive does no work.
    assert_eq!(sums.energy[Term::WallWork], 0.0);
}

#[test]
fn body_forces_in_some_lanes_only_leave_the_others_bit_for_bit_as_without() {
    // Four lanes: no body forces, air drag, charge damping, both. The balls carry -0.0
    // force components and spins, moving against a bowl in motion, so that adding a lane's
    // zero drag (+0.0 here) would turn them into +0.0: each lane must equal its own f64
    // update, ledger terms included.
    use crate::f64x4::{F64x4, M64x4};
    let lanes: [StepParams; 4] = std::array::from_fn(|l| {
        let mut p = params(0.3 * l as f64, [0.0, 0.0, 0.5, 0.2][l]);
        p.drag_factor = [0.0, 0.01, 0.0, 0.02][l];
        p.bowl.velocity = Vec3::new(1.0 + l as f64, -0.5, 0.25);
        p.bowl.spin = 3.0 * l as f64;
        p
    });
    let n = 3;
    let x0: Vec<Vec3> = (0..n).map(|k| Vec3::new(0.01 * k as f64, -0.02, 0.3)).collect();
    let v0: Vec<Vec3> = (0..n).map(|k| Vec3::new(-0.0, 0.5 * k as f64 - 0.7, -0.0)).collect();
    let f0: Vec<Vec3> = (0..n).map(|k| Vec3::new(-0.0, -0.0, -M * G + k as f64)).collect();
    let t0: Vec<Vec3> = (0..n).map(|_| Vec3::new(-0.0, 0.0, -0.0)).collect();
    // Each lane alone in f64.
    // Per lane: force, velocity and position after the update, and the step's sums.
    type Update = (Vec<Vec3>, Vec<Vec3>, Vec<Vec3>, StepSums);
    let single: Vec<Update> = lanes
        .iter()
        .map(|p| {
            let (mut x, mut v, mut w) = (x0.clone(), v0.clone(), t0.clone());
            let (mut force, mut torque) = (f0.clone(), t0.clone());
            let (mut v_mid, mut w_mid, mut terms) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n], vec![BallTerms::default(); n]);
            let run = BallRun {
                force: &mut force,
                torque: &mut torque,
                x: &mut x,
                v: &mut v,
                w: &mut w,
                v_mid: &mut v_mid,
                w_mid: &mut w_mid,
                terms: &mut terms,
            };
            advance_balls(&BodyParams::of(p), run, &mut BodyScratch::default()).unwrap();
            let mut sums = StepSums::default();
            add_ball_terms(p, &terms, &mut sums);
            (force, v, x, sums)
        })
        .collect();
    // The four in lanes.
    let b: [BodyParams; 4] = lanes.each_ref().map(BodyParams::of);
    let g = |f: &dyn Fn(&BodyParams) -> f64| F64x4(b.each_ref().map(f));
    let g3 = |v: [Vec3; 4]| Vector3::new(F64x4(v.map(|c| c.x)), F64x4(v.map(|c| c.y)), F64x4(v.map(|c| c.z)));
    let body = BodyParams {
        dt: g(&|b| b.dt),
        weight: g(&|b| b.weight),
        alpha: g(&|b| b.alpha),
        kick_v: g(&|b| b.kick_v),
        kick_w: g(&|b| b.kick_w),
        spin_drag: g(&|b| b.spin_drag),
        has_spin_drag: false,
        drag_factor: g(&|b| b.drag_factor),
        charge_rate: g(&|b| b.charge_rate),
        body_forces: M64x4::from(b.map(|b| b.body_forces)),
        has_body_forces: true,
        bowl: BowlFrame { centre: g3(b.map(|b| b.bowl.centre)), velocity: g3(b.map(|b| b.bowl.velocity)), spin: g(&|b| b.bowl.spin) },
    };
    let wide = |v: &[Vec3]| -> Vec<Vector3<F64x4>> { v.iter().map(|c| g3([*c; 4])).collect() };
    let (mut x, mut v, mut w) = (wide(&x0), wide(&v0), wide(&t0));
    let (mut force, mut torque) = (wide(&f0), wide(&t0));
    let (mut v_mid, mut w_mid, mut terms) = (wide(&t0), wide(&t0), vec![BallTerms::<F64x4>::default(); n]);
    let run = BallRun {
        force: &mut force,
        torque: &mut torque,
        x: &mut x,
        v: &mut v,
        w: &mut w,
        v_mid: &mut v_mid,
        w_mid: &mut w_mid,
        terms: &mut terms,
    };
    advance_balls(&body, run, &mut BodyScratch::default()).unwrap();
    let mut sums = StepSums::<F64x4>::default();
    add_ball_energy(body.body_forces, &terms, &mut sums);
    let bits = |v: &[Vec3]| -> Vec<u64> { v.iter().flat_map(|c| c.iter().map(|x| x.to_bits()).collect::<Vec<_>>()).collect() };
    let lane = |v: &[Vector3<F64x4>], l: usize| -> Vec<Vec3> { v.iter().map(|c| Vec3::new(c.x.0[l], c.y.0[l], c.z.0[l])).collect() };
    for (l, (f1, v1, x1, s1)) in single.iter().enumerate() {
        assert_eq!(bits(&lane(&force, l)), bits(f1), "force, lane {l}");
        assert_eq!(bits(&lane(&v, l)), bits(v1), "velocity, lane {l}");
        assert_eq!(bits(&lane(&x, l)), bits(x1), "position, lane {l}");
        let energy: Vec<u64> = sums.energy.0.iter().map(|t| t.0[l].to_bits()).collect();
        assert_eq!(energy, s1.energy.0.map(f64::to_bits).to_vec(), "ledger terms, lane {l}");
    }
    // The -0.0 components of lane 0 (no body forces) are still -0.0 after the update.
    assert!(single[0].1[0].x.is_sign_negative() && single[0].1[0].x == 0.0);
}

#[test]
fn rolling_torque_in_some_lanes_only_leaves_the_others_bit_for_bit_as_without() {
    // A ball-ball and a ball-wall contact whose forces add -0.0 to torques of -0.0; the
    // rolling torque is on in lanes 0 and 2 only (zero in the others, where adding its
    // +0.0 would make +0.0): each lane must equal the f64 scatter with its own setting.
    use crate::f64x4::{F64x4, M64x4};
    let on = [true, false, true, false];
    let rolling: [Vec3; 4] = std::array::from_fn(|l| if on[l] { Vec3::new(0.1 * (l + 1) as f64, -0.2, 0.3) } else { Vec3::zeros() });
    let pc = |r: Vec3| PairContact {
        a: 0,
        b: 1,
        lever_a: Vec3::new(1.0, 1.0, -1.0),
        lever_b: Vec3::new(-1.0, -1.0, 1.0),
        force: Vec3::new(-0.0, -0.0, -0.0),
        rolling: r,
        ..PairContact::default()
    };
    let touch = WallTouch { lever_a: Vec3::new(1.0, 1.0, -1.0), ..WallTouch::default() };
    let law = ContactForces { force: Vec3::new(-0.0, -0.0, -0.0), ..ContactForces::default() };
    let extras = |r: Vec3| WallExtras { work: [0.0, if r == Vec3::zeros() { 0.0 } else { -0.5 }], rolling: r };
    let single: Vec<(Vec<Vec3>, f64)> = (0..4)
        .map(|l| {
            let (mut force, mut torque) = (vec![Vec3::zeros(); 2], vec![Vec3::new(-0.0, -0.0, -0.0); 2]);
            let mut sums = StepSums::default();
            let mut to = Scatter { force: &mut force, torque: &mut torque, rolling: on[l], sums: &mut sums };
            scatter_pair(&pc(rolling[l]), true, &mut to);
            scatter_wall(1, true, &touch, &law, &extras(rolling[l]), &mut to);
            (torque, sums.energy[Term::WallWork])
        })
        .collect();
    let g3 = |v: [Vec3; 4]| Vector3::new(F64x4(v.map(|c| c.x)), F64x4(v.map(|c| c.y)), F64x4(v.map(|c| c.z)));
    let s3 = |v: Vec3| g3([v; 4]);
    let z = F64x4([0.0; 4]);
    let wide_pc = PairContact {
        slot: 0,
        a: 0,
        b: 1,
        lever_a: s3(pc(Vec3::zeros()).lever_a),
        lever_b: s3(pc(Vec3::zeros()).lever_b),
        force: s3(law.force),
        rolling: g3(rolling),
        dashpot_normal: s3(Vec3::zeros()),
        dashpot_shear: s3(Vec3::zeros()),
        friction: z,
        strain: z,
        dissipation: [z; 3],
    };
    let wide_touch = WallTouch {
        normal: s3(touch.normal),
        overlap: z,
        lever_a: s3(touch.lever_a),
        wall_velocity: s3(touch.wall_velocity),
        v_rel: s3(touch.v_rel),
    };
    let wide_law = ContactForces {
        force: s3(law.force),
        dashpot_normal: s3(Vec3::zeros()),
        dashpot_shear: s3(Vec3::zeros()),
        normal_spring: z,
        normal_total: z,
        sliding: M64x4::from([false; 4]),
        strain_energy: z,
        friction: z,
    };
    let e: [WallExtras; 4] = rolling.map(extras);
    let wide_extras = WallExtras { work: [z, F64x4(e.map(|e| e.work[1]))], rolling: g3(rolling) };
    let (mut force, mut torque) = (vec![s3(Vec3::zeros()); 2], vec![s3(Vec3::new(-0.0, -0.0, -0.0)); 2]);
    let mut sums = StepSums::<F64x4>::default();
    let (all, rolls) = (M64x4::from([true; 4]), M64x4::from(on));
    let mut to = Scatter { force: &mut force, torque: &mut torque, rolling: rolls, sums: &mut sums };
    scatter_pair(&wide_pc, all, &mut to);
    scatter_wall(1, all, &wide_touch, &wide_law, &wide_extras, &mut to);
    for (l, (t1, work)) in single.iter().enumerate() {
        for b in 0..2 {
            let lane = [torque[b].x.0[l], torque[b].y.0[l], torque[b].z.0[l]].map(f64::to_bits);
            assert_eq!(lane, [t1[b].x, t1[b].y, t1[b].z].map(f64::to_bits), "torque on ball {b}, lane {l}");
        }
        assert_eq!(sums.energy[Term::WallWork].0[l].to_bits(), work.to_bits(), "wall work, lane {l}");
    }
    // A -0.0 the contact left in a lane without rolling resistance is still there.
    assert!(single[1].0[0].x == 0.0 && single[1].0[0].x.is_sign_negative());
}

#[test]
fn blocks_do_not_change_a_ball_and_the_first_bad_ball_is_named() {
    // 150 balls span three blocks of 64; each ball's update depends on itself only, so the
    // threaded step's chunks (whose blocks start elsewhere) give the same bits.
    let p = params(0.7, 0.3);
    let x: Vec<Vec3> = (0..150).map(|k| Vec3::new(0.001 * k as f64, 0.0, 0.5)).collect();
    let v: Vec<Vec3> = (0..150).map(|k| Vec3::new((k as f64).sin(), (k as f64).cos(), 0.1 * k as f64 - 7.0)).collect();
    let (xs, vs, _, out) = update(&p, &x, &v);
    out.unwrap();
    for k in [0, 63, 64, 127, 128, 149] {
        let (xk, vk, _, _) = update(&p, &x[k..k + 1], &v[k..k + 1]);
        assert_eq!((xk[0], vk[0]), (xs[k], vs[k]), "ball {k}");
    }
    let mut bad = v.clone();
    bad[70].y = f64::NAN;
    assert_eq!(update(&p, &x, &bad).3, Err(70));
}
