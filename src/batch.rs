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

/// Run `work` on the mills of `items` in groups that can share lanes (consecutive in order of
/// [`lane_shape`], at most [`LANES`] a group; every other mill alone), the groups in parallel,
/// and give the results back in the order of `items` (an item that is an error stays one).
/// The grouping does not depend on the number of threads, and each lane's result is its
/// mill's own run bit for bit, so the results depend on neither.
fn in_groups(items: Vec<Result<Mill>>, work: impl Fn(&mut [&mut Mill]) -> Vec<Result<()>> + Sync) -> Vec<Result<Mill>> {
    let shapes: Vec<Option<LaneShape>> =
        items.iter().map(|m| if uses_lanes() { m.as_ref().ok().and_then(lane_shape) } else { None }).collect();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut open: Vec<usize> = Vec::new(); // groups still taking members
    for k in 0..items.len() {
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
    let mut slots: Vec<Option<Result<Mill>>> = items.into_iter().map(Some).collect();
    let owned: Vec<Vec<(usize, Result<Mill>)>> =
        groups.iter().map(|g| g.iter().map(|&k| (k, slots[k].take().expect("each item in one group"))).collect()).collect();
    let done: Vec<Vec<(usize, Result<Mill>)>> = owned
        .into_par_iter()
        .map(|group| {
            let (ok, failed): (Vec<_>, Vec<_>) = group.into_iter().partition(|(_, m)| m.is_ok());
            let (index, mut mills): (Vec<usize>, Vec<Mill>) = ok.into_iter().map(|(k, m)| (k, m.expect("partitioned"))).unzip();
            let mut refs: Vec<&mut Mill> = mills.iter_mut().collect();
            let outcomes = work(&mut refs);
            let mut out: Vec<(usize, Result<Mill>)> =
                index.into_iter().zip(mills).zip(outcomes).map(|((k, m), r)| (k, r.map(|_| m))).collect();
            out.extend(failed);
            out
        })
        .collect();
    for (k, m) in done.into_iter().flatten() {
        slots[k] = Some(m);
    }
    slots.into_iter().map(|m| m.expect("every item comes back")).collect()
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
