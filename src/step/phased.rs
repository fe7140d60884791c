//! The phased step (more than one chunk, on a rayon pool): each phase over chunks of pairs or
//! balls, the sums taken serially in the plain loop's order, so that its result is the fused
//! loop's bit for bit.

use super::contacts::{Contacts, Failure, History, Start, WallBit};
use super::sums::{BallTerms, Scatter, StepSums, add_ball_terms, add_dissipation};
use super::walls::{WallContactOut, needs_wall_tests, wall_dissipation, wall_law, wall_touch};
use super::{BallRun, Balls, BodyParams, Chunk, MidStep, NOT_FINITE, PairContact, StepParams, Workspace, advance_balls};
use super::{pair_contact, pair_dissipation, scatter_pair, scatter_wall};
use crate::contact::Law;
use crate::energy::Term;
use crate::impacts::ContactHistory;
use crate::math::Vec3;
use crate::neighbors::PairSlot;
use rayon::prelude::*;

/// The first failure over the chunks, in chunk order (the plain loop's order).
fn first_failure<C>(chunks: &mut [Chunk<C>]) -> Result<(), (usize, String)> {
    chunks.iter_mut().find_map(|c| c.error.take()).map_or(Ok(()), Err)
}

/// Run `f` on every view, serially in order, or on the pool.
fn drive<V: Send>(pool: Option<&rayon::ThreadPool>, views: impl Iterator<Item = V>, f: impl Fn(usize, V) + Sync + Send) {
    match pool {
        None => views.enumerate().for_each(|(c, v)| f(c, v)),
        Some(pool) => {
            let views: Vec<V> = views.collect();
            pool.install(|| views.into_par_iter().enumerate().for_each(|(c, v)| f(c, v)));
        }
    }
}

/// The phases on the pool, each over chunks of pairs or balls.
pub(super) fn step_phased<L: Law>(
    p: &StepParams<L>,
    s: Balls<'_>,
    ws: &mut Workspace,
    pool: &rayon::ThreadPool,
    chunks: usize,
) -> Result<StepSums, (usize, String)> {
    let pool = Some(pool);
    let n = s.x.len();
    let n_pairs = s.neighbors.pairs.len();
    let pair_len = n_pairs.div_ceil(chunks).max(1);
    let ball_len = n.div_ceil(chunks).max(1);
    let Workspace { pair_chunks, wall_chunks, terms, force, torque, v_mid, w_mid, body_chunks, .. } = ws;
    pair_chunks.resize_with(chunks, Default::default);
    wall_chunks.resize_with(chunks, Default::default);
    pair_chunks.iter_mut().for_each(Chunk::clear);
    wall_chunks.iter_mut().for_each(Chunk::clear);
    terms.resize(n, BallTerms::default());
    v_mid.resize(n, Vec3::zeros());
    w_mid.resize(n, Vec3::zeros());
    let (x, v, w): (&[Vec3], &[Vec3], &[Vec3]) = (s.x, s.v, s.w);
    let cx = Contacts::of(p);
    let at = Start { x, v, w };

    // 1. Ball-ball contacts.
    let list = &mut *s.neighbors;
    let views = list.pairs.chunks_mut(pair_len).zip(list.histories.chunks_mut(pair_len)).zip(pair_chunks.iter_mut());
    type PairView<'v> = ((&'v mut [PairSlot], &'v mut [ContactHistory]), &'v mut Chunk<PairContact>);
    drive(pool, views, |c, ((slots, hists), out): PairView<'_>| {
        let base = c * pair_len;
        out.fill(|contacts, stiffness, events| {
            for (k, (slot, hist)) in slots.iter_mut().zip(hists.iter_mut()).enumerate() {
                let (i, j) = (slot.i as usize, slot.j as usize);
                let found = pair_contact(&cx, &at, base + k, i, j, &mut slot.active, hist, events).map_err(Failure::of_mill)?;
                if let Some((_, (pc, released))) = found {
                    contacts.push(pc);
                    if !L::CONSTANT_SHEAR {
                        stiffness.push(released);
                    }
                }
            }
            Ok(())
        });
    });
    first_failure(pair_chunks)?;

    // 2. Ball-wall contacts.
    let views = s.wall_history.chunks_mut(3 * ball_len).zip(s.wall_open.chunks_mut(ball_len)).zip(wall_chunks.iter_mut());
    type WallView<'v> = ((&'v mut [ContactHistory], &'v mut [u8]), &'v mut Chunk<WallContactOut>);
    drive(pool, views, |c, ((hists, open), out): WallView<'_>| {
        let base = c * ball_len;
        out.fill(|contacts, stiffness, events| {
            for (k, (hists, open)) in hists.as_chunks_mut::<3>().0.iter_mut().zip(open.iter_mut()).enumerate() {
                let i = base + k;
                if !needs_wall_tests(&cx, &x[i], *open != 0) {
                    continue;
                }
                let ball = at.ball(i);
                for (wi, hist) in hists.iter_mut().enumerate() {
                    let found =
                        wall_touch(&cx, &ball, wi, &mut WallBit { flags: open, wall: wi }, hist, events).map_err(Failure::of_mill)?;
                    if let Some((touching, touch)) = found {
                        let (law, extras, released) = wall_law(&cx, &ball, wi, touching, &touch, hist);
                        contacts.push(WallContactOut { ball: i as u32, wall: wi as u32, touch, law, extras, dissipation: [0.0; 3] });
                        if !L::CONSTANT_SHEAR {
                            stiffness.push(released);
                        }
                    }
                }
            }
            Ok(())
        });
    });
    first_failure(wall_chunks)?;

    // 3. The contacts' forces into per-ball sums, serially in the plain loop's order (pairs in
    //    list order, then walls ball by ball): cheap next to finding them.
    let mut sums = StepSums::default();
    force.clear();
    force.resize(n, Vec3::new(0.0, 0.0, -p.mass * p.gravity));
    torque.clear();
    torque.resize(n, Vec3::zeros());
    let mut to = Scatter { force, torque, rolling: cx.rolling.on, sums: &mut sums };
    for pc in pair_chunks.iter().flat_map(|c| &c.contacts) {
        scatter_pair(pc, true, &mut to);
    }
    for wc in wall_chunks.iter().flat_map(|c| &c.contacts) {
        scatter_wall(wc.ball as usize, true, &wc.touch, &wc.law, &wc.extras, &mut to);
    }
    // What the changes of k_t released, in the same order (pairs in list order, then walls
    // ball by ball), a sum of its own.
    if !L::CONSTANT_SHEAR {
        let pairs = pair_chunks.iter().flat_map(|c| &c.stiffness);
        for released in pairs.chain(wall_chunks.iter().flat_map(|c| &c.stiffness)) {
            to.sums.energy[Term::ShearStiffness] += released;
        }
    }

    // 4. The ball update over chunks of balls.
    body_chunks.resize_with(chunks, Default::default);
    let views = force
        .chunks_mut(ball_len)
        .zip(torque.chunks_mut(ball_len))
        .zip(s.x.chunks_mut(ball_len))
        .zip(s.v.chunks_mut(ball_len))
        .zip(s.w.chunks_mut(ball_len))
        .zip(v_mid.chunks_mut(ball_len))
        .zip(w_mid.chunks_mut(ball_len))
        .zip(terms.chunks_mut(ball_len))
        .zip(body_chunks.iter_mut());
    let first_failure = std::sync::Mutex::new(None::<usize>);
    let body_params = BodyParams::of(p);
    drive(pool, views, |c, ((((((((force, torque), x), v), w), v_mid), w_mid), terms), scratch)| {
        let run = BallRun { force, torque, x, v, w, v_mid, w_mid, terms };
        if let Err(k) = advance_balls(&body_params, run, scratch) {
            let i = c * ball_len + k;
            let mut first = first_failure.lock().unwrap_or_else(|e| e.into_inner());
            if first.is_none_or(|b| i < b) {
                *first = Some(i);
            }
        }
    });
    if let Some(i) = first_failure.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err((i, NOT_FINITE.to_string()));
    }

    // 5. Dashpot and rolling dissipation at the mid-step velocities.
    let (v_mid, w_mid): (&[Vec3], &[Vec3]) = (v_mid, w_mid);
    let mid = MidStep { v: v_mid, w: w_mid, omega_bowl: Vec3::new(0.0, 0.0, p.bowl.spin), dt: p.dt };
    let views = s.neighbors.histories.chunks_mut(pair_len).zip(pair_chunks.iter_mut());
    drive(pool, views, |c, (hists, out): (&mut [ContactHistory], &mut Chunk<PairContact>)| {
        let base = c * pair_len;
        for pc in out.contacts.iter_mut() {
            pc.dissipation = pair_dissipation(pc, &mid);
            hists[pc.slot as usize - base].add_dissipated(1, pc.dissipation);
        }
    });
    let views = s.wall_history.chunks_mut(3 * ball_len).zip(wall_chunks.iter_mut());
    drive(pool, views, |c, (hists, out): (&mut [ContactHistory], &mut Chunk<WallContactOut>)| {
        let base = 3 * c * ball_len;
        for wc in out.contacts.iter_mut() {
            wc.dissipation =
                wall_dissipation(wc.ball as usize, &wc.touch, &wc.law.dashpot_normal, &wc.law.dashpot_shear, &wc.extras.rolling, &mid);
            hists[3 * wc.ball as usize + wc.wall as usize - base].add_dissipated(1, wc.dissipation);
        }
    });

    // 6. The remaining sums, in the plain loop's order: balls, then pairs and walls; events likewise.
    add_ball_terms(p, terms, &mut sums);
    for chunk in pair_chunks.iter() {
        chunk.contacts.iter().for_each(|pc| add_dissipation(&mut sums, true, pc.dissipation));
    }
    for chunk in wall_chunks.iter() {
        chunk.contacts.iter().for_each(|wc| add_dissipation(&mut sums, true, wc.dissipation));
    }
    for chunk in pair_chunks.iter() {
        chunk.events.iter().for_each(|e| s.impacts.record(*e));
    }
    for chunk in wall_chunks.iter() {
        chunk.events.iter().for_each(|e| s.impacts.record(*e));
    }
    Ok(sums)
}
