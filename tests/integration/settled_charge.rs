//! A charge settled in one mill and continued in another (what a process-pool sweep does with
//! `Mill::settle_for_transfer` / `Mill::continue_settled`) gives the run of a mill that settles
//! alone, bit for bit. The neighbour list is rebuilt from the state's positions there, so its
//! rebuild count is a timing figure: it may differ, and is left out of the comparison.

use planetmill::config::MillConfig;
use planetmill::error::Error;
use planetmill::mill::Mill;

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
    out
}

fn settled(cfg: &MillConfig) -> (MillConfig, planetmill::mill::MillState) {
    let source = cfg.settle_key();
    let mut mill = Mill::new(source.clone()).expect("valid");
    mill.settle_for_transfer().expect("stable");
    (source, mill.state())
}

#[test]
fn continued_charges_equal_charges_settled_alone() {
    let paper = MillConfig { settle_seconds: 0.01, ..MillConfig::default() };
    // 2e-5 m: a skin so small that the list is rebuilt every few steps, at other steps in the
    // continued mill than in the one that settled alone (their rebuild counts differ).
    let mut bases: Vec<MillConfig> = [1e-3, 2e-5, 0.0].map(|skin| MillConfig { neighbor_skin: skin, ..paper.clone() }).to_vec();
    // 200 balls: many pair contacts, a cell-list search.
    bases.push(planetmill::packing::scaled_bowl(&MillConfig { settle_seconds: 0.005, ..paper.clone() }, 200, 0.35).expect("fits"));
    for base in bases {
        let skin = base.neighbor_skin;
        let (source, state) = settled(&base);
        for (k, (speed, ramp)) in [(200.0, 0.0), (500.0, 0.003), (0.0, 0.0)].into_iter().enumerate() {
            let cfg = MillConfig { speed_rpm: speed, ramp_seconds: ramp, ..base.clone() };
            let paths = k == 1;
            let mut alone = Mill::new(cfg.clone()).expect("valid");
            alone.series_mut().record_balls = paths;
            alone.set_keep_impact_log(paths);
            alone.run(0.01, 1e-3).expect("stable");
            let mut went_on = Mill::continue_settled(cfg, &source, state.clone(), 0.0, |m| {
                m.series_mut().record_balls = paths;
                m.set_keep_impact_log(paths);
            })
            .expect("same charge");
            went_on.run(0.01, 1e-3).expect("stable");
            assert_eq!(bits(&mut went_on), bits(&mut alone), "skin {skin}, {} balls, run {k}", base.n_balls);
        }
    }
}

#[test]
fn a_continuation_needs_a_settled_state_of_the_same_charge() {
    let base = MillConfig { settle_seconds: 0.002, ..MillConfig::default() };
    let (source, state) = settled(&base);
    let other = MillConfig { seed: 7, ..base.clone() };
    let refused = Mill::continue_settled(other, &source, state.clone(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(m)) if m.contains("speed_rpm")));
    let bad = MillConfig { speed_rpm: -1.0, ..base.clone() };
    let refused = Mill::continue_settled(bad, &source, state.clone(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::Config { field, .. }) if field == "speed_rpm"));
    let fresh = Mill::new(base.clone()).expect("valid").state();
    let refused = Mill::continue_settled(base.clone(), &source, fresh, 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(m)) if m.contains("not yet milling")));
    let mut milled = Mill::new(base.clone()).expect("valid");
    milled.run(0.001, 0.0).expect("stable");
    let refused = Mill::continue_settled(base.clone(), &source, milled.state(), 0.0, |_| {});
    assert!(matches!(refused, Err(Error::State(_))));
    assert!(matches!(milled.settle_for_transfer(), Err(Error::State(_))));
}
