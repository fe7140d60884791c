//! A charge settled in one mill and continued in another (what a process-pool sweep does with
//! `Mill::settle_for_transfer` / `Mill::continue_settled`) gives the run of a mill that settles
//! alone, bit for bit, including its neighbour-list rebuilds.

use planetmill::config::MillConfig;
use planetmill::error::Error;
use planetmill::mill::{Mill, SettledList};

/// Everything a run leaves behind, as bit patterns.
fn bits(mill: &mut Mill) -> Vec<u64> {
    let mut out: Vec<u64> = mill.ledger().values().map(f64::to_bits).to_vec();
    let s = mill.state();
    out.extend(s.positions.iter().chain(&s.velocities).chain(&s.spins).flat_map(|p| p.iter().map(|c| c.to_bits()).collect::<Vec<_>>()));
    out.extend(mill.series().columns.iter().flat_map(|c| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>()));
    out.extend(mill.series().positions_bowl.iter().flat_map(|p| p.iter().map(|c| c.to_bits()).collect::<Vec<_>>()));
    out.push(mill.impacts().kinds[0].count);
    out.push(mill.impacts().kinds[1].count);
    out.push(mill.impacts().log.len() as u64);
    out.push(mill.neighbor_rebuilds());
    out
}

fn settled(cfg: &MillConfig) -> (MillConfig, planetmill::mill::MillState, SettledList) {
    let source = cfg.settle_key();
    let mut mill = Mill::new(source.clone()).expect("valid");
    let reference = mill.settle_for_transfer().expect("stable");
    let list = SettledList { reference, pairs: mill.listed_pair_indices(), rebuilds: mill.neighbor_rebuilds() };
    (source, mill.state(), list)
}

#[test]
fn continued_charges_equal_charges_settled_alone() {
    for skin in [1e-3, 2e-5, 0.0] {
        let base = MillConfig { settle_seconds: 0.01, neighbor_skin: skin, ..MillConfig::default() };
        let (source, state, list) = settled(&base);
        for (k, (speed, ramp)) in [(200.0, 0.0), (500.0, 0.003), (0.0, 0.0)].into_iter().enumerate() {
            let cfg = MillConfig { speed_rpm: speed, ramp_seconds: ramp, ..base.clone() };
            let paths = k == 1;
            let mut alone = Mill::new(cfg.clone()).expect("valid");
            alone.series_mut().record_balls = paths;
            alone.set_keep_impact_log(paths);
            alone.run(0.01, 1e-3).expect("stable");
            let mut went_on = Mill::continue_settled(cfg, &source, state.clone(), list.clone(), 0.0, |m| {
                m.series_mut().record_balls = paths;
                m.set_keep_impact_log(paths);
            })
            .expect("same charge");
            went_on.run(0.01, 1e-3).expect("stable");
            assert_eq!(bits(&mut went_on), bits(&mut alone), "skin {skin}, run {k}");
        }
    }
}

#[test]
fn a_continuation_needs_a_settled_state_of_the_same_charge() {
    let base = MillConfig { settle_seconds: 0.002, ..MillConfig::default() };
    let (source, state, list) = settled(&base);
    let other = MillConfig { seed: 7, ..base.clone() };
    let refused = Mill::continue_settled(other, &source, state.clone(), list.clone(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(m)) if m.contains("speed_rpm")));
    let bad = MillConfig { speed_rpm: -1.0, ..base.clone() };
    let refused = Mill::continue_settled(bad, &source, state.clone(), list.clone(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::Config { field, .. }) if field == "speed_rpm"));
    let fresh = Mill::new(base.clone()).expect("valid").state();
    let refused = Mill::continue_settled(base.clone(), &source, fresh, list.clone(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(m)) if m.contains("not yet milling")));
    let mut milled = Mill::new(base.clone()).expect("valid");
    milled.run(0.001, 0.0).expect("stable");
    let refused = Mill::continue_settled(base.clone(), &source, milled.state(), list.clone(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(_))));
    assert!(matches!(milled.settle_for_transfer(), Err(Error::State(_))));
    let unsorted = SettledList { pairs: vec![(3, 1)], ..list };
    let refused = Mill::continue_settled(base, &source, state, unsorted, 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(m)) if m.contains("sorted")));
}
