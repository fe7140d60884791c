//! Criterion benchmarks of the kernel: the paper's 15-ball mill per step, large charges on 1 and
//! 2 threads, batches of paper mills, and the batch path per lane width. `cargo bench` (all),
//! `cargo bench -- paper_mill` (one group). Throughput is reported in steps (paper mill, batch)
//! or ball-steps (large charges).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use planetmill::config::ContactLawKind;
use planetmill::packing::{lattice_pile, scaled_bowl};
use planetmill::{Mill, MillConfig, batch::run_batch};
use std::hint::black_box;
use std::time::Duration;

/// Steps of the paper's mill (settled, milling), 10 000 steps per iteration.
fn bench_paper_mill(c: &mut Criterion) {
    let mut group = c.benchmark_group("paper_mill");
    group.sample_size(20).measurement_time(Duration::from_secs(8));
    for speed in [200.0, 400.0] {
        let cfg = MillConfig { speed_rpm: speed, settle_seconds: 0.2, ..MillConfig::default() };
        let mut mill = Mill::new(cfg).unwrap();
        mill.run(0.05, 0.0).unwrap();
        group.throughput(Throughput::Elements(10_000));
        group.bench_with_input(BenchmarkId::from_parameter(speed), &speed, |b, _| b.iter(|| mill.run_steps(black_box(10_000), 0).unwrap()));
    }
    group.finish();
}

/// One step of the paper's mill at 400 r/min under each contact law, at the same dt (2.5e-7 s)
/// so that the two laws step the same motion's contacts; 10 000 steps per iteration. The target
/// of issue 22: Hertz–Mindlin at most 1.2x the linear law.
fn bench_contact_law(c: &mut Criterion) {
    let mut group = c.benchmark_group("contact_law");
    group.sample_size(20).measurement_time(Duration::from_secs(8));
    for law in [ContactLawKind::Linear, ContactLawKind::HertzMindlin] {
        let cfg = MillConfig { contact_law: law, settle_seconds: 0.2, dt: Some(2.5e-7), ..MillConfig::default() };
        let mut mill = Mill::new(cfg).unwrap();
        mill.run(0.05, 0.0).unwrap();
        group.throughput(Throughput::Elements(10_000));
        group.bench_function(law.name(), |b| b.iter(|| mill.run_steps(black_box(10_000), 0).unwrap()));
    }
    group.finish();
}

/// Large charges on a lattice in a bowl filled to 35 %, settled 2 ms and milled 0.5 ms at
/// 400 r/min, then stepped on 1 and 2 threads. Throughput in ball-steps.
fn bench_large_charges(c: &mut Criterion) {
    let mut group = c.benchmark_group("large_charge");
    group.sample_size(10).measurement_time(Duration::from_secs(6));
    for n in [100usize, 1_000, 10_000] {
        let base = MillConfig { settle_seconds: 0.002, dt: Some(1.5e-7), ..MillConfig::default() };
        let cfg = scaled_bowl(&base, n, 0.35).unwrap();
        let positions = lattice_pile(&cfg).unwrap();
        let mut mill = Mill::with_positions(cfg, positions).unwrap();
        mill.set_threads(0).unwrap();
        mill.run(0.0005, 0.0).unwrap();
        let steps = (200_000 / n as u64).max(10);
        group.throughput(Throughput::Elements(steps * n as u64));
        for threads in [1usize, 2] {
            mill.set_threads(threads).unwrap();
            group.bench_with_input(BenchmarkId::new(format!("threads{threads}"), n), &n, |b, _| {
                b.iter(|| mill.run_steps(black_box(steps), 0).unwrap())
            });
        }
    }
    group.finish();
}

/// K paper mills settled 10 ms and milled 10 ms by one `run_batch` on all cores.
fn bench_batch(c: &mut Criterion) {
    let mut group = c.benchmark_group("batch");
    group.sample_size(10).measurement_time(Duration::from_secs(10));
    for k in [1usize, 4, 8] {
        let configs: Vec<MillConfig> =
            (0..k).map(|i| MillConfig { settle_seconds: 0.01, seed: 1 + i as u64, ..MillConfig::default() }).collect();
        let steps_each = (0.02 / configs[0].dt()).round() as u64;
        group.throughput(Throughput::Elements(k as u64 * steps_each));
        let threads = if k == 1 { 1 } else { 0 };
        group.bench_with_input(BenchmarkId::from_parameter(k), &k, |b, _| {
            b.iter(|| {
                for r in run_batch(black_box(&configs), 0.01, 0.0, threads) {
                    r.unwrap();
                }
            })
        });
    }
    group.finish();
}

/// The batch path per lane width: K paper mills (different seeds and speeds) settled 10 ms and
/// milled 10 ms by one `run_batch` on one thread, mills one at a time (`lanes1`) or four in the
/// lanes of one group (`lanes4`, `planetmill::lanes`; the same results bit for bit);
/// `_effects`: rolling resistance, air drag and charge damping mixed between the mills.
fn bench_batch_lanes(c: &mut Criterion) {
    let mut group = c.benchmark_group("batch_lanes");
    group.sample_size(10).measurement_time(Duration::from_secs(10));
    for (k, effects) in [(4usize, false), (8, false), (4, true)] {
        let configs: Vec<MillConfig> = (0..k)
            .map(|i| {
                let cfg =
                    MillConfig { settle_seconds: 0.01, seed: 1 + i as u64, speed_rpm: 200.0 + 40.0 * i as f64, ..MillConfig::default() };
                if !effects {
                    return cfg;
                }
                let (rolling_friction, air_drag_cd, charge_damping) =
                    [(0.05, 0.0, 0.0), (0.0, 800.0, 0.0), (0.02, 0.0, 25.0), (0.1, 1600.0, 50.0)][i % 4];
                MillConfig { rolling_friction, air_drag_cd, charge_damping, ..cfg }
            })
            .collect();
        let steps_each = (0.02 / configs[0].dt()).round() as u64;
        group.throughput(Throughput::Elements(k as u64 * steps_each));
        for width in [1usize, 4] {
            let name = format!("lanes{width}{}", if effects { "_effects" } else { "" });
            group.bench_with_input(BenchmarkId::new(name, k), &k, |b, _| {
                let before = planetmill::uses_lanes();
                planetmill::allow_lanes(width > 1);
                b.iter(|| {
                    for r in run_batch(black_box(&configs), 0.01, 0.0, 1) {
                        r.unwrap();
                    }
                });
                planetmill::allow_lanes(before);
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_paper_mill, bench_contact_law, bench_large_charges, bench_batch, bench_batch_lanes);
criterion_main!(benches);
