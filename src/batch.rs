//! Many independent mills stepped at once on all cores (a sweep, a calibration).

use crate::config::MillConfig;
use crate::error::Result;
use crate::mill::Mill;
use rayon::prelude::*;

/// Build, settle and mill each config for `seconds`, sampling every `sample_interval`, on a
/// rayon pool of `threads` threads (0: all cores). Results keep the order of `configs`.
pub fn run_batch(configs: &[MillConfig], seconds: f64, sample_interval: f64, threads: usize) -> Vec<Result<Mill>> {
    run_batch_with(configs, seconds, sample_interval, threads, |_, _| {})
}

/// [`run_batch`], calling `prepare(k, mill)` on the k-th mill before it runs (to switch on its
/// ball paths or impact log, say).
pub fn run_batch_with(
    configs: &[MillConfig],
    seconds: f64,
    sample_interval: f64,
    threads: usize,
    prepare: impl Fn(usize, &mut Mill) + Sync,
) -> Vec<Result<Mill>> {
    let job = |(k, cfg): (usize, &MillConfig)| -> Result<Mill> {
        let mut mill = Mill::new(cfg.clone())?;
        prepare(k, &mut mill);
        mill.run(seconds, sample_interval)?;
        Ok(mill)
    };
    match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(pool) => pool.install(|| configs.par_iter().enumerate().map(job).collect()),
        Err(_) => configs.iter().enumerate().map(job).collect(),
    }
}
