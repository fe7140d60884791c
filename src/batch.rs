//! Many independent mills stepped at once on all cores (a sweep, a calibration).

use crate::config::MillConfig;
use crate::error::Result;
use crate::lanes::{LANES, LaneShape, lane_shape, run_in_lanes, settle_in_lanes, uses_lanes};
use crate::mill::Mill;
use rayon::prelude::*;

/// Build, settle and mill each config for `seconds`, sampling every `sample_interval`, on a
/// rayon pool of `threads` threads (0: all cores). Results keep the order of `configs`.
pub fn run_batch(configs: &[MillConfig], seconds: f64, sample_interval: f64, threads: usize) -> Vec<Result<Mill>> {
    run_batch_with(configs, seconds, sample_interval, threads, |_, _| {})
}

/// [`run_batch`], calling `prepare(k, mill)` on the k-th mill before it runs (to switch on its
/// ball paths or impact log, say).
///
/// Runs that differ only in their disc speed (and speed ramp) share one settle: the disc is at
/// rest until milling starts, so their settled charges are the same bit for bit, and each run
/// continues from a copy. A run's `wall_seconds` then includes the shared settle's.
///
/// Mills of one shape (ball count, ball, bowl, time step, code path of the contact law) settle
/// and mill in groups of [`LANES`], lane k of the SIMD registers holding mill k
/// ([`crate::lanes`]); each run's results equal its own single run bit for bit. A run's
/// `wall_seconds` then is its group's.
pub fn run_batch_with(
    configs: &[MillConfig],
    seconds: f64,
    sample_interval: f64,
    threads: usize,
    prepare: impl Fn(usize, &mut Mill) + Sync,
) -> Vec<Result<Mill>> {
    // Group the runs: the first run of each group settles, the others copy it.
    let keys: Vec<(MillConfig, (bool, bool))> = (0..configs.len()).map(|k| (configs[k].settle_key(), setup(&prepare, k))).collect();
    // An invalid config settles (fails) on its own, so that its error stays its own.
    let valid: Vec<bool> = configs.iter().map(|c| c.validate().is_ok()).collect();
    let mut leader = vec![0usize; configs.len()];
    for k in 0..configs.len() {
        leader[k] = (0..k).find(|&j| valid[j] && valid[k] && leader[j] == j && keys[j] == keys[k]).unwrap_or(k);
    }
    let leaders: Vec<usize> = (0..configs.len()).filter(|&k| leader[k] == k).collect();
    let run = || -> Vec<Result<Mill>> {
        // The leaders settle, mills of one shape in the lanes of one group (crate::lanes).
        let fresh: Vec<Result<Mill>> = leaders
            .par_iter()
            .map(|&k| {
                let mut mill = Mill::new(configs[k].clone())?;
                prepare(k, &mut mill);
                Ok(mill)
            })
            .collect();
        let settled = in_groups(fresh, settle_in_lanes);
        // Every run continues from a copy of its leader's charge, then mills.
        let copies: Vec<Result<Mill>> = (0..configs.len())
            .into_par_iter()
            .map(|k| {
                let at = leaders.binary_search(&leader[k]).expect("every group has a leader");
                settled[at].as_ref().map_err(Clone::clone)?.settled_copy_for(configs[k].clone())
            })
            .collect();
        in_groups(copies, |mills| run_in_lanes(mills, seconds, sample_interval))
    };
    match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(pool) => pool.install(run),
        Err(_) => run(),
    }
}

/// Mill each of `mills` (built already: continued from a shared settle or a milled charge, or
/// fresh) for `seconds`, sampling every `sample_interval`, on a rayon pool of `threads` threads
/// (0: all cores), as [`Mill::run`] each: a mill not milling yet settles first (mills of one
/// shape in lanes, [`settle_in_lanes`]), then mills of one shape mill in groups of [`LANES`]
/// ([`run_in_lanes`]), each group falling back to the plain path as in [`run_batch`]. Each
/// mill's results equal its own `run` bit for bit (but for `wall_seconds`, its group's, and the
/// neighbour list's rebuild count); the outcomes keep the order of `mills`. Invalid durations
/// fail every mill, untouched, as `run` would.
pub fn mill_many(mills: &mut [&mut Mill], seconds: f64, sample_interval: f64, threads: usize) -> Vec<Result<()>> {
    let checked = crate::config::check_duration("seconds", seconds).and(crate::config::check_duration("sample_interval", sample_interval));
    if let Err(e) = checked {
        return mills.iter().map(|_| Err(e.clone())).collect();
    }
    let mut run = || -> Vec<Result<()>> {
        let fresh: Vec<usize> = (0..mills.len()).filter(|&k| !mills[k].is_milling()).collect();
        let mut outcomes: Vec<Result<()>> = (0..mills.len()).map(|_| Ok(())).collect();
        {
            let mut settling: Vec<&mut Mill> = mills.iter_mut().filter(|m| !m.is_milling()).map(|m| &mut **m).collect();
            for (&k, r) in fresh.iter().zip(in_groups_mut(&mut settling, settle_in_lanes)) {
                outcomes[k] = r;
            }
        }
        let ready: Vec<usize> = (0..mills.len()).filter(|&k| outcomes[k].is_ok()).collect();
        let mut milling: Vec<&mut Mill> = mills.iter_mut().zip(&outcomes).filter(|(_, r)| r.is_ok()).map(|(m, _)| &mut **m).collect();
        let milled = in_groups_mut(&mut milling, |group| run_in_lanes(group, seconds, sample_interval));
        for (&k, r) in ready.iter().zip(milled) {
            outcomes[k] = r;
        }
        outcomes
    };
    match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(pool) => pool.install(run),
        Err(_) => run(),
    }
}

/// Which items share lanes, given each item's shape (`None`: it runs alone): consecutive in
/// order of [`lane_shape`], at most [`LANES`] a group. The grouping depends on the shapes and
/// their order only (not on the number of threads).
fn lane_groups(shapes: &[Option<LaneShape>]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut open: Vec<usize> = Vec::new(); // groups still taking members
    for k in 0..shapes.len() {
        let joined = shapes[k]
            .as_ref()
            .and_then(|shape| open.iter().position(|&g| shapes[groups[g][0]].as_ref() == Some(shape) && groups[g].len() < LANES));
        match joined {
            Some(at) => groups[open[at]].push(k),
            None => {
                groups.push(vec![k]);
                if shapes[k].is_some() {
                    open.push(groups.len() - 1);
                }
            }
        }
        open.retain(|&g| groups[g].len() < LANES);
    }
    groups
}

/// Run `work` on `mills` in groups that can share lanes ([`lane_groups`]; every other mill
/// alone), the groups in parallel, and give the outcomes back in the order of `mills`. Each
/// lane's result is its mill's own run bit for bit, so the results depend on neither the
/// grouping nor the threads.
fn in_groups_mut(mills: &mut [&mut Mill], work: impl Fn(&mut [&mut Mill]) -> Vec<Result<()>> + Sync) -> Vec<Result<()>> {
    let shapes: Vec<Option<LaneShape>> = mills.iter().map(|m| if uses_lanes() { lane_shape(m) } else { None }).collect();
    let groups = lane_groups(&shapes);
    let mut slots: Vec<Option<&mut Mill>> = mills.iter_mut().map(|m| Some(&mut **m)).collect();
    let owned: Vec<Vec<(usize, &mut Mill)>> =
        groups.iter().map(|g| g.iter().map(|&k| (k, slots[k].take().expect("each mill in one group"))).collect()).collect();
    let done: Vec<Vec<(usize, Result<()>)>> = owned
        .into_par_iter()
        .map(|group| {
            let (index, mut refs): (Vec<usize>, Vec<&mut Mill>) = group.into_iter().unzip();
            let outcomes = work(&mut refs);
            index.into_iter().zip(outcomes).collect()
        })
        .collect();
    let mut out: Vec<Option<Result<()>>> = (0..mills.len()).map(|_| None).collect();
    for (k, r) in done.into_iter().flatten() {
        out[k] = Some(r);
    }
    out.into_iter().map(|r| r.expect("every mill comes back")).collect()
}

/// [`in_groups_mut`] over owned items: the mills of `items` in groups, an item that is an
/// error staying one (and out of every group).
fn in_groups(mut items: Vec<Result<Mill>>, work: impl Fn(&mut [&mut Mill]) -> Vec<Result<()>> + Sync) -> Vec<Result<Mill>> {
    let outcomes = {
        let mut refs: Vec<&mut Mill> = items.iter_mut().filter_map(|m| m.as_mut().ok()).collect();
        in_groups_mut(&mut refs, work)
    };
    let mut outcomes = outcomes.into_iter();
    items.into_iter().map(|m| m.and_then(|mill| outcomes.next().expect("one outcome per mill").map(|_| mill))).collect()
}

/// What `prepare` switches on for run `k` (ball paths, impact log): it shows in the first
/// sample, taken at the end of the settle, so only runs set up alike share a settle.
fn setup(prepare: &(impl Fn(usize, &mut Mill) + Sync), k: usize) -> (bool, bool) {
    let mut probe = Mill::new(MillConfig { n_balls: 1, ..MillConfig::default() }).expect("a one-ball mill is valid");
    prepare(k, &mut probe);
    (probe.series().record_balls, probe.impacts().keep_log)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    /// Everything a run leaves behind that the shared settle could change, as bit patterns.
    fn bits(mill: &mut Mill) -> Vec<u64> {
        let mut out: Vec<u64> = mill.ledger().values().map(f64::to_bits).to_vec();
        let s = mill.state();
        out.extend(s.positions.iter().chain(&s.velocities).chain(&s.spins).flat_map(|p| p.iter().map(|c| c.to_bits()).collect::<Vec<_>>()));
        out.extend(mill.series().columns.iter().flat_map(|c| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>()));
        out.push(mill.impacts().kinds[0].count);
        out
    }

    #[test]
    fn runs_that_share_a_settle_equal_runs_that_settle_alone() {
        let base = MillConfig { settle_seconds: 0.02, ..MillConfig::default() };
        let configs = vec![
            MillConfig { speed_rpm: 200.0, ..base.clone() },
            MillConfig { speed_rpm: 500.0, ramp_seconds: 0.002, ..base.clone() },
            MillConfig { speed_rpm: 300.0, seed: 9, ..base.clone() },
            MillConfig { speed_rpm: 400.0, ..base.clone() },
        ];
        let keys: Vec<MillConfig> = configs.iter().map(MillConfig::settle_key).collect();
        assert!(keys[0] == keys[1] && keys[1] == keys[3] && keys[2] != keys[0], "three runs share a settle");
        // Impact log on for run 1 only: it settles on its own.
        let batch = run_batch_with(&configs, 0.005, 1e-3, 2, |k, m| m.set_keep_impact_log(k == 1));
        for (k, (cfg, shared)) in configs.iter().zip(batch).enumerate() {
            let mut alone = Mill::new(cfg.clone()).expect("valid");
            alone.set_keep_impact_log(k == 1);
            alone.run(0.005, 1e-3).expect("stable");
            let mut shared = shared.expect("stable");
            assert_eq!(bits(&mut shared), bits(&mut alone), "run {k}");
            assert_eq!(shared.impacts().log.len(), alone.impacts().log.len());
        }
    }

    #[test]
    fn mills_built_already_and_milled_together_equal_their_own_runs() {
        // Four copies of one settled charge (one lane shape), a fresh mill that settles first, and
        // one whose settle fails: each ends as its own `run`, bit for bit, or with its error.
        let base = MillConfig { settle_seconds: 0.01, dt: Some(2.5e-7), ..MillConfig::default() };
        let mut leader = Mill::new(base.clone()).expect("valid");
        leader.settle().expect("stable");
        let mut built: Vec<Mill> = [200.0, 300.0, 400.0, 500.0]
            .iter()
            .map(|&s| leader.settled_copy_for(MillConfig { speed_rpm: s, ..base.clone() }).expect("same charge"))
            .collect();
        built.push(Mill::new(MillConfig { seed: 3, ..base.clone() }).expect("valid"));
        built.push(Mill::new(MillConfig { max_overlap_fraction: 1e-4, ..base.clone() }).expect("valid"));
        let mut alone = built.clone();
        let was_allowed = uses_lanes();
        crate::lanes::allow_lanes(true);
        let outcomes = {
            let mut refs: Vec<&mut Mill> = built.iter_mut().collect();
            mill_many(&mut refs, 0.005, 1e-3, 2)
        };
        crate::lanes::allow_lanes(was_allowed);
        assert!(built[..4].iter().all(|m| m.lane_steps() == 20_000), "the copies milled in lanes");
        assert!(outcomes[..5].iter().all(Result::is_ok) && matches!(outcomes[5], Err(Error::Unstable { .. })));
        for (k, (mill, outcome)) in built.iter_mut().zip(outcomes).enumerate() {
            let single = alone[k].run(0.005, 1e-3);
            match (outcome, single) {
                (Ok(()), Ok(())) => assert_eq!(bits(mill), bits(&mut alone[k]), "mill {k}"),
                (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "mill {k}"),
                (a, b) => panic!("mill {k}: {a:?} together, {b:?} alone"),
            }
        }
        let mut one = Mill::new(base).expect("valid");
        assert!(matches!(&mill_many(&mut [&mut one], -1.0, 1e-3, 1)[0], Err(Error::Config { field, .. }) if field == "seconds"));
        assert!(!one.is_milling(), "untouched");
    }

    #[test]
    fn a_settled_copy_needs_a_settled_mill_and_may_change_only_the_speed() {
        let cfg = MillConfig { settle_seconds: 0.002, ..MillConfig::default() };
        let fresh = Mill::new(cfg.clone()).expect("valid");
        assert!(matches!(fresh.settled_copy_for(cfg.clone()), Err(Error::State(_))));
        let mut settled = Mill::new(cfg.clone()).expect("valid");
        settled.settle().expect("stable");
        assert!(settled.settled_copy_for(MillConfig { speed_rpm: 250.0, ramp_seconds: 0.1, ..cfg.clone() }).is_ok());
        assert!(matches!(settled.settled_copy_for(MillConfig { seed: 5, ..cfg.clone() }), Err(Error::State(m)) if m.contains("speed_rpm")));
        assert!(
            matches!(settled.settled_copy_for(MillConfig { speed_rpm: -3.0, ..cfg }), Err(Error::Config { field, .. }) if field == "speed_rpm")
        );
    }

    #[test]
    fn an_invalid_run_fails_alone_in_a_shared_settle() {
        let base = MillConfig { settle_seconds: 0.005, ..MillConfig::default() };
        let configs = vec![MillConfig { speed_rpm: -1.0, ..base.clone() }, base.clone(), MillConfig { speed_rpm: 300.0, ..base }];
        let out = run_batch(&configs, 0.001, 0.0, 1);
        assert!(matches!(&out[0], Err(Error::Config { field, .. }) if field == "speed_rpm"));
        assert!(out[1].is_ok() && out[2].is_ok());
    }
}
