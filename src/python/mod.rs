//! The Python binding, `planetmill._core`: conversions in, a call into the core, conversions out.
//! No physics lives here.

mod convert;

use crate::batch::{mill_many as mill_batch, run_batch_with};
use crate::config::MillConfig;
use crate::error::Error;
use crate::kinematics::BowlMotion;
use crate::mill::Mill;
use crate::monitor::SERIES_NAMES;
use convert::{config_from_dict, config_to_dict, ledger_to_dict, state_from_dict, state_to_dict, vec3_array};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

create_exception!(planetmill, PlanetmillError, PyException, "Base class of every planetmill error.");
create_exception!(planetmill, ConfigError, PlanetmillError, "A setting is outside its allowed range.");
create_exception!(planetmill, InstabilityError, PlanetmillError, "The integration blew up.");
create_exception!(planetmill, StateError, PlanetmillError, "A saved state could not be restored.");

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match &e {
            Error::Config { .. } => ConfigError::new_err(e.to_string()),
            Error::Unstable { .. } => InstabilityError::new_err(e.to_string()),
            Error::State(_) => StateError::new_err(e.to_string()),
        }
    }
}

/// A planetary mill with its charge of balls.
///
/// Parameters
/// ----------
/// config : planetmill.MillConfig or dict
///     The settings (a dict: by name, missing keys take the paper's defaults).
/// positions : array of shape (N, 3), optional
///     Ball centres in bowl coordinates [m] (e.g. ``lattice_pile(config)``); default: the
///     seeded poured pile.
#[pyclass(name = "Mill", module = "planetmill._core")]
pub struct PyMill {
    inner: Mill,
}

#[pymethods]
impl PyMill {
    #[new]
    #[pyo3(signature = (config, positions = None))]
    fn new(config: &Bound<'_, PyAny>, positions: Option<PyReadonlyArray2<'_, f64>>) -> PyResult<Self> {
        let cfg = config_from_dict(config)?;
        let inner = match positions {
            None => Mill::new(cfg)?,
            Some(p) => {
                let a = p.as_array();
                if a.ncols() != 3 {
                    return Err(Error::config("positions", format!("an array of shape {:?}", a.shape()), "an array of shape (N, 3)").into());
                }
                let points = a.rows().into_iter().map(|r| crate::math::Vec3::new(r[0], r[1], r[2])).collect();
                Mill::with_positions(cfg, points)?
            }
        };
        Ok(Self { inner })
    }

    /// Settle the balls at rest under gravity (if not done yet) and start milling.
    fn settle(&mut self, py: Python<'_>) -> PyResult<()> {
        let inner = &mut self.inner;
        Ok(py.detach(|| inner.settle())?)
    }

    /// Mill for ``seconds`` [s], sampling the series every ``sample_interval`` [s] (0: never).
    /// Settles first when needed. The GIL is released while stepping.
    #[pyo3(signature = (seconds, sample_interval = 1e-3))]
    fn run(&mut self, py: Python<'_>, seconds: f64, sample_interval: f64) -> PyResult<()> {
        let inner = &mut self.inner;
        // Ctrl-C is looked at between chunks of steps, so a long run can be interrupted.
        let mut signal: Option<PyErr> = None;
        let outcome = py.detach(|| {
            inner.run_with_check(seconds, sample_interval, || match Python::attach(|py| py.check_signals()) {
                Ok(()) => false,
                Err(e) => {
                    signal = Some(e);
                    true
                }
            })
        });
        outcome?;
        match signal {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Mill for ``n_steps`` steps, sampling every ``sample_every`` steps (0: never).
    #[pyo3(signature = (n_steps, sample_every = 0))]
    fn run_steps(&mut self, py: Python<'_>, n_steps: u64, sample_every: u64) -> PyResult<()> {
        let inner = &mut self.inner;
        Ok(py.detach(|| inner.run_steps(n_steps, sample_every))?)
    }

    /// Restart the energy sums and impact statistics from the current state (as at the start of
    /// milling); use after ``restore`` of a hand-made state.
    fn reset_ledger(&mut self) {
        self.inner.reset_ledger();
    }

    /// Record one sample of the series now.
    fn sample(&mut self) {
        self.inner.sample();
    }

    /// Milling time [s] (negative while settling).
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    /// Steps since the start of milling (negative while settling).
    #[getter]
    fn step_index(&self) -> i64 {
        self.inner.step_index()
    }

    /// Whether milling has begun.
    #[getter]
    fn is_milling(&self) -> bool {
        self.inner.is_milling()
    }

    /// Wall-clock time spent stepping [s].
    #[getter]
    fn wall_seconds(&self) -> f64 {
        self.inner.wall_seconds()
    }

    /// Neighbour-list rebuilds so far.
    #[getter]
    fn neighbor_rebuilds(&self) -> u64 {
        self.inner.neighbor_rebuilds()
    }

    /// Steps the settle phase ran: settle_seconds / dt, or fewer when it ended at rest
    /// (settle_rest_speed); 0 before the settle.
    #[getter]
    fn settle_steps_run(&self) -> u64 {
        self.inner.settle_steps_run()
    }

    /// Steps this mill ran in the lanes of a batch group (``run_many``: mills of one shape
    /// stepped four at a time in lockstep) rather than alone; the results are the same bit for
    /// bit either way (a diagnostic).
    #[getter]
    fn lane_steps(&self) -> u64 {
        self.inner.lane_steps()
    }

    /// The settings in use, as a dict.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_to_dict(py, self.inner.config())
    }

    /// Ball centres, shape (N, 3) [m], lab frame.
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_array(py, self.inner.positions())
    }

    /// Ball centres, shape (N, 3) [m], bowl coordinates (origin at the bottom centre).
    fn positions_bowl<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_array(py, &self.inner.positions_bowl())
    }

    /// Ball velocities at the last half step, shape (N, 3) [m/s], lab frame.
    fn velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_array(py, self.inner.velocities())
    }

    /// Ball angular velocities at the last half step, shape (N, 3) [rad/s], lab frame.
    fn spins<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_array(py, self.inner.spins())
    }

    /// Lab-frame kinetic energy now [J].
    fn kinetic_lab(&self) -> f64 {
        self.inner.kinetic_lab()
    }

    /// Kinetic energy relative to the bowl's rigid motion now [J].
    fn kinetic_bowl(&self) -> f64 {
        self.inner.kinetic_bowl()
    }

    /// The energy sums [J] and the balance residual, as a dict.
    fn ledger<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        ledger_to_dict(py, self.inner.ledger())
    }

    /// Record ball positions (bowl frame) and velocities with each sample (default off).
    #[setter]
    fn set_record_balls(&mut self, on: bool) {
        self.inner.series_mut().record_balls = on;
    }

    /// Threads used to step this mill (default 1; 0 on setting: all cores). Charges of fewer
    /// than 256 balls step serially. Results are bit-identical for every thread count.
    #[getter]
    fn threads(&self) -> usize {
        self.inner.threads()
    }

    #[setter]
    fn set_threads(&mut self, threads: usize) -> PyResult<()> {
        Ok(self.inner.set_threads(threads)?)
    }

    /// Heap bytes the mill holds now [B], excluding the sampled series and impact log.
    #[getter]
    fn heap_bytes(&self) -> usize {
        self.inner.heap_bytes()
    }

    /// Keep every impact event, not only the statistics (default off).
    #[setter]
    fn set_keep_impact_log(&mut self, on: bool) {
        self.inner.set_keep_impact_log(on);
    }

    /// The sampled series: a dict of 1-D arrays (``time`` [s] and the energy sums [J]); with
    /// ``record_balls``, also ``positions_bowl``, ``velocities`` and ``spins`` of shape (samples, N, 3).
    fn series<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.series();
        let d = PyDict::new(py);
        for (name, col) in SERIES_NAMES.iter().zip(&s.columns) {
            d.set_item(*name, col.clone().into_pyarray(py))?;
        }
        if s.record_balls && !s.positions_bowl.is_empty() {
            let n = self.inner.positions().len();
            let shape = (s.positions_bowl.len() / n, n, 3);
            let flat = |v: &[crate::math::Vec3]| -> Vec<f64> { v.iter().flat_map(|p| [p.x, p.y, p.z]).collect() };
            let pos = numpy::ndarray::Array3::from_shape_vec(shape, flat(&s.positions_bowl)).map_err(|e| Error::State(e.to_string()))?;
            let vel = numpy::ndarray::Array3::from_shape_vec(shape, flat(&s.velocities)).map_err(|e| Error::State(e.to_string()))?;
            d.set_item("positions_bowl", pos.into_pyarray(py))?;
            let spins = numpy::ndarray::Array3::from_shape_vec(shape, flat(&s.spins)).map_err(|e| Error::State(e.to_string()))?;
            d.set_item("velocities", vel.into_pyarray(py))?;
            d.set_item("spins", spins.into_pyarray(py))?;
        }
        Ok(d)
    }

    /// Impact statistics since the start of milling: per contact kind (``ball_ball``,
    /// ``ball_wall``) a dict with ``count``, sums of ``impact_energy`` [J], ``dissipated`` [J],
    /// ``approach_speed`` [m/s] and ``duration`` [s], and log-binned histograms (10 bins per
    /// decade from ``energy_hist_min`` [J] and ``speed_hist_min`` [m/s]).
    fn impacts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let stats = self.inner.impacts();
        let d = PyDict::new(py);
        for (name, k) in ["ball_ball", "ball_wall"].iter().zip(&stats.kinds) {
            let e = PyDict::new(py);
            e.set_item("count", k.count)?;
            e.set_item("impact_energy_sum", k.impact_energy_sum)?;
            e.set_item("dissipated_sum", k.dissipated_sum)?;
            e.set_item("approach_speed_sum", k.approach_speed_sum)?;
            e.set_item("duration_sum", k.duration_sum)?;
            e.set_item("energy_hist", k.energy_hist.to_vec().into_pyarray(py))?;
            e.set_item("speed_hist", k.speed_hist.to_vec().into_pyarray(py))?;
            d.set_item(*name, e)?;
        }
        d.set_item("energy_hist_min", crate::impacts::ENERGY_HIST_MIN)?;
        d.set_item("speed_hist_min", crate::impacts::SPEED_HIST_MIN)?;
        d.set_item("bins_per_decade", 10)?;
        Ok(d)
    }

    /// The full impact log (with ``keep_impact_log``): a dict of 1-D arrays ``kind`` (0 ball-ball,
    /// 1 ball-wall), ``t_start`` [s], ``duration`` [s], ``approach_speed`` [m/s],
    /// ``impact_energy`` [J], ``peak_force`` [N], ``dissipated`` [J].
    fn impact_log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let log = &self.inner.impacts().log;
        let d = PyDict::new(py);
        d.set_item("kind", log.iter().map(|e| e.kind as i64).collect::<Vec<_>>().into_pyarray(py))?;
        type Column = (&'static str, fn(&crate::impacts::ImpactEvent) -> f64);
        let cols: [Column; 6] = [
            ("t_start", |e| e.t_start),
            ("duration", |e| e.duration),
            ("approach_speed", |e| e.approach_speed),
            ("impact_energy", |e| e.impact_energy),
            ("peak_force", |e| e.peak_force),
            ("dissipated", |e| e.dissipated),
        ];
        for (name, f) in cols {
            d.set_item(name, log.iter().map(f).collect::<Vec<_>>().into_pyarray(py))?;
        }
        Ok(d)
    }

    /// The full dynamic state (for checkpoints) as a dict of arrays and numbers.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        state_to_dict(py, &self.inner.state())
    }

    /// Restore a state taken with ``state()`` from a mill of the same config.
    fn restore(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        Ok(self.inner.restore(state_from_dict(state)?)?)
    }

    /// Settle the charge (the disc at rest) and return it for ``Mill.from_settled``, which
    /// continues it as the mill of any config that differs only in ``speed_rpm`` and
    /// ``ramp_seconds``, bit for bit as if that mill had settled itself (but for the timing
    /// figure ``neighbor_rebuilds``). A dict of plain arrays and numbers (picklable): the
    /// ``state()`` after the settle, ``config`` (this mill's) and ``wall_seconds`` (of the
    /// settle). Refused once the mill has settled.
    fn settle_shared<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let inner = &mut self.inner;
        py.detach(|| inner.settle_for_transfer())?;
        let d = state_to_dict(py, &self.inner.state())?;
        d.set_item("config", config_to_dict(py, self.inner.config())?)?;
        d.set_item("wall_seconds", self.inner.wall_seconds())?;
        Ok(d)
    }

    /// The mill of ``config`` continuing from ``settled`` (from ``Mill.settle_shared`` of a mill
    /// whose config differs only in ``speed_rpm`` and ``ramp_seconds``): milling starts as after
    /// its own settle (energy sums restarted, series sampled at t = 0, no impacts yet), and the
    /// run is bit-identical to one that settled itself. ``record_balls`` and ``keep_impact_log``
    /// as the attributes of that name (they must be known before the first sample).
    ///
    /// Raises ConfigError for an invalid config, StateError naming the settings that differ
    /// for a charge of another config, or for a state that is not a settled, not yet milling one.
    #[staticmethod]
    #[pyo3(signature = (config, settled, record_balls = false, keep_impact_log = false))]
    fn from_settled(config: &Bound<'_, PyAny>, settled: &Bound<'_, PyDict>, record_balls: bool, keep_impact_log: bool) -> PyResult<Self> {
        let cfg = config_from_dict(config)?;
        let bad = |m: String| PyErr::from(Error::State(format!("invalid settled charge: {m}")));
        let get = |key: &str| settled.get_item(key)?.ok_or_else(|| bad(format!("missing '{key}'")));
        let source = config_from_dict(&get("config")?)?;
        let state = state_from_dict(settled)?;
        let wall: f64 = get("wall_seconds")?.extract().map_err(|_| bad("'wall_seconds' must be a number".into()))?;
        let inner = Mill::continue_settled(cfg, &source, state, wall, |m| {
            m.series_mut().record_balls = record_balls;
            m.set_keep_impact_log(keep_impact_log);
        })?;
        Ok(Self { inner })
    }
}

/// Validate a config dict; return the complete config as it runs (defaults filled in, an unset
/// ``dt`` resolved to the recommended step) or raise ConfigError.
#[pyfunction]
fn validate_config<'py>(py: Python<'py>, config: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    let cfg = config_from_dict(config)?;
    cfg.validate()?;
    config_to_dict(py, &cfg.resolved())
}

/// Whether the serial step runs its AVX2 copy (bit-identical to the baseline copy; only faster).
#[pyfunction]
fn uses_avx2() -> bool {
    crate::uses_avx2()
}

/// Allow (default) or forbid the AVX2 copy of the serial step, process-wide; for comparisons.
#[pyfunction]
fn allow_avx2(allowed: bool) {
    crate::allow_avx2(allowed)
}

/// Whether ``run_many`` steps mills of one shape in the lanes of one group (four in lockstep;
/// bit-identical to running them alone).
#[pyfunction]
fn uses_lanes() -> bool {
    crate::uses_lanes()
}

/// Allow or forbid the lanes in ``run_many``, process-wide (default: allowed when the CPU has
/// AVX2, decided at run time, where they are faster than the plain path; off on older CPUs).
#[pyfunction]
fn allow_lanes(allowed: bool) {
    crate::allow_lanes(allowed)
}

/// The default config (the paper's mill at 400 r/min) as a dict; ``dt`` is None: the
/// recommended step of the config it runs in.
#[pyfunction]
fn default_config(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    config_to_dict(py, &MillConfig::default())
}

/// Every setting of a config, in order, as a list of dicts with the keys ``name``, ``type``
/// (``float``, ``int``, ``str`` or ``float | None``), ``default`` (None: unset; for ``dt``, the
/// recommended step), ``unit`` (SI, '' for dimensionless), ``range`` (the allowed values, in
/// words) and ``doc`` (one line). These are the keys of a config file's top level or its
/// ``[mill]`` table (the same names either way); a ``[run]`` table holds ``seconds`` and
/// ``sample_interval``, which are not settings of the model.
#[pyfunction]
fn config_schema(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for f in MillConfig::schema() {
        let d = PyDict::new(py);
        d.set_item("name", f.name)?;
        d.set_item("type", f.type_name)?;
        d.set_item("default", convert::value_to_py(py, &f.default)?)?;
        d.set_item("unit", f.unit)?;
        d.set_item("range", f.range)?;
        d.set_item("doc", f.doc)?;
        out.append(d)?;
    }
    Ok(out)
}

/// Refuse a simulated duration or interval [s] that is not a finite number >= 0 (ConfigError
/// naming ``name``); return it.
#[pyfunction]
#[pyo3(signature = (seconds, name = "seconds"))]
fn check_duration(seconds: f64, name: &str) -> PyResult<f64> {
    crate::config::check_duration(name, seconds)?;
    Ok(seconds)
}

/// What the settle of a config depends on, as a config dict: the config as it runs with
/// ``speed_rpm`` and ``ramp_seconds`` 0 (the disc is at rest until milling starts). Configs
/// with equal keys settle alike, bit for bit (``MillConfig::settle_key``).
#[pyfunction]
fn settle_key<'py>(py: Python<'py>, config: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    config_to_dict(py, &config_from_dict(config)?.settle_key())
}

/// Absolute bowl spin per unit disc speed for a config's kinematics reading (``-speed_ratio``
/// in the paper's reading, ``1 - speed_ratio`` disc-relative), as the kernel moves the bowl.
#[pyfunction]
fn bowl_spin_factor(config: &Bound<'_, PyAny>) -> PyResult<f64> {
    Ok(BowlMotion::new(&config_from_dict(config)?).spin_factor)
}

/// Mass of one ball of a config [kg], as the kernel uses it.
#[pyfunction]
fn ball_mass(config: &Bound<'_, PyAny>) -> PyResult<f64> {
    Ok(config_from_dict(config)?.ball_mass())
}

/// The recommended time step for a config [s]: 0.3 of the stability limit, at most ACCURATE_DT (2.5e-7).
#[pyfunction]
fn recommended_dt(config: &Bound<'_, PyAny>) -> PyResult<f64> {
    Ok(config_from_dict(config)?.recommended_dt())
}

/// The stability limit of the time step for a config [s].
#[pyfunction]
fn critical_dt(config: &Bound<'_, PyAny>) -> PyResult<f64> {
    Ok(config_from_dict(config)?.critical_dt())
}

/// The bowl's prescribed motion at milling times ``t`` [s]: a dict of arrays ``centre_x``,
/// ``centre_y`` [m], ``velocity_x``, ``velocity_y`` [m/s], ``spin`` [rad/s], ``angle`` [rad].
#[pyfunction]
fn bowl_motion<'py>(py: Python<'py>, config: &Bound<'py, PyAny>, t: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyDict>> {
    let motion = BowlMotion::new(&config_from_dict(config)?);
    let states: Vec<_> = t.as_array().iter().map(|&ti| motion.at(ti)).collect();
    let d = PyDict::new(py);
    let col = |f: fn(&crate::kinematics::BowlState) -> f64| -> Bound<'py, PyArray1<f64>> {
        states.iter().map(f).collect::<Vec<_>>().into_pyarray(py)
    };
    d.set_item("centre_x", col(|s| s.centre.x))?;
    d.set_item("centre_y", col(|s| s.centre.y))?;
    d.set_item("velocity_x", col(|s| s.velocity.x))?;
    d.set_item("velocity_y", col(|s| s.velocity.y))?;
    d.set_item("spin", col(|s| s.spin))?;
    d.set_item("angle", col(|s| s.angle))?;
    Ok(d)
}

/// ``config`` with its bowl scaled (height / radius kept) so that ``n_balls`` balls fill the
/// share ``filling`` of the bowl volume (0 < filling <= 0.55), as a dict.
#[pyfunction]
#[pyo3(signature = (config, n_balls, filling = 0.35))]
fn scaled_bowl<'py>(py: Python<'py>, config: &Bound<'py, PyAny>, n_balls: usize, filling: f64) -> PyResult<Bound<'py, PyDict>> {
    let cfg = crate::packing::scaled_bowl(&config_from_dict(config)?, n_balls, filling)?;
    config_to_dict(py, &cfg)
}

/// Ball centres [m], shape (N, 3), bowl coordinates, of a dense face-centred cubic charge
/// filled from the bottom (for ``Mill(config, positions)``; large charges settle fast from it).
#[pyfunction]
fn lattice_pile<'py>(py: Python<'py>, config: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let cfg = config_from_dict(config)?;
    Ok(vec3_array(py, &crate::packing::lattice_pile(&cfg)?))
}

/// Build, settle and mill every config of ``configs`` for ``seconds`` on ``threads`` threads
/// (0: all cores), with the GIL released. Returns, in order, a ``Mill`` or the exception that
/// run raised.
#[pyfunction]
#[pyo3(signature = (configs, seconds, sample_interval = 1e-3, threads = 0))]
fn run_many<'py>(
    py: Python<'py>,
    configs: &Bound<'py, PyList>,
    seconds: f64,
    sample_interval: f64,
    threads: usize,
) -> PyResult<Bound<'py, PyList>> {
    let cfgs = configs.iter().map(|c| config_from_dict(&c)).collect::<PyResult<Vec<_>>>()?;
    // Per run: (record_balls, keep_impact_log), as the dict gives them (default off).
    let flags = configs
        .iter()
        .map(|c| {
            // A MillConfig carries no flags: both off.
            let Ok(d) = c.cast::<PyDict>() else { return Ok((false, false)) };
            let flag = |key: &str| -> PyResult<bool> {
                match d.get_item(key)? {
                    None => Ok(false),
                    Some(v) if v.is_instance_of::<pyo3::types::PyBool>() => v.extract(),
                    Some(v) => Err(Error::config(key, v.repr()?, "True or False").into()),
                }
            };
            Ok((flag("record_balls")?, flag("keep_impact_log")?))
        })
        .collect::<PyResult<Vec<_>>>()?;
    let prepare = |k: usize, mill: &mut Mill| {
        let (record_balls, keep_impact_log) = flags[k];
        mill.series_mut().record_balls = record_balls;
        mill.set_keep_impact_log(keep_impact_log);
    };
    let results = py.detach(|| run_batch_with(&cfgs, seconds, sample_interval, threads, prepare));
    let out = PyList::empty(py);
    for r in results {
        match r {
            Ok(mill) => out.append(Py::new(py, PyMill { inner: mill })?)?,
            Err(e) => out.append(PyErr::from(e).into_value(py))?,
        }
    }
    Ok(out)
}

/// Mill every ``Mill`` of ``mills`` (built already: ``Mill.from_settled``, a restored milled
/// charge, or fresh) for ``seconds`` [s], sampling every ``sample_interval`` [s], on ``threads``
/// threads (0: all cores), with the GIL released, each as its own ``run`` would: a mill not
/// milling yet settles first; mills of one shape (``lane_steps``) step four at a time in the
/// lanes of one group, each bit for bit its own run (but for ``wall_seconds``, its group's, and
/// ``neighbor_rebuilds``), and a group in which any lane fails runs the plain path. Returns, in
/// order, None or the exception that mill's run raised. A mill may appear once only.
#[pyfunction]
#[pyo3(signature = (mills, seconds, sample_interval = 1e-3, threads = 0))]
fn mill_many<'py>(
    py: Python<'py>,
    mills: &Bound<'py, PyList>,
    seconds: f64,
    sample_interval: f64,
    threads: usize,
) -> PyResult<Bound<'py, PyList>> {
    let mut seen = std::collections::HashSet::new();
    let mut borrowed: Vec<PyRefMut<'py, PyMill>> = Vec::with_capacity(mills.len());
    for (k, m) in mills.iter().enumerate() {
        if !seen.insert(m.as_ptr() as usize) {
            return Err(Error::config("mills", format!("the same Mill twice (entry {k})"), "each Mill once").into());
        }
        let mill = m.cast_into::<PyMill>().map_err(|e| Error::config("mills", format!("entry {k}: {e}"), "a list of Mill"))?;
        borrowed.push(mill.try_borrow_mut()?);
    }
    let mut refs: Vec<&mut Mill> = borrowed.iter_mut().map(|r| &mut r.inner).collect();
    let outcomes = py.detach(|| mill_batch(&mut refs, seconds, sample_interval, threads));
    let out = PyList::empty(py);
    for r in outcomes {
        match r {
            Ok(()) => out.append(py.None())?,
            Err(e) => out.append(PyErr::from(e).into_value(py))?,
        }
    }
    Ok(out)
}

/// The compiled core of planetmill.
#[pymodule(name = "_core")]
fn planetmill_core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyMill>()?;
    m.add_function(wrap_pyfunction!(validate_config, m)?)?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(config_schema, m)?)?;
    m.add_function(wrap_pyfunction!(check_duration, m)?)?;
    m.add_function(wrap_pyfunction!(settle_key, m)?)?;
    m.add_function(wrap_pyfunction!(bowl_spin_factor, m)?)?;
    m.add_function(wrap_pyfunction!(ball_mass, m)?)?;
    m.add_function(wrap_pyfunction!(critical_dt, m)?)?;
    m.add_function(wrap_pyfunction!(recommended_dt, m)?)?;
    m.add_function(wrap_pyfunction!(bowl_motion, m)?)?;
    m.add_function(wrap_pyfunction!(run_many, m)?)?;
    m.add_function(wrap_pyfunction!(mill_many, m)?)?;
    m.add_function(wrap_pyfunction!(scaled_bowl, m)?)?;
    m.add_function(wrap_pyfunction!(lattice_pile, m)?)?;
    m.add_function(wrap_pyfunction!(uses_avx2, m)?)?;
    m.add_function(wrap_pyfunction!(allow_avx2, m)?)?;
    m.add_function(wrap_pyfunction!(uses_lanes, m)?)?;
    m.add_function(wrap_pyfunction!(allow_lanes, m)?)?;
    let py = m.py();
    m.add("PlanetmillError", py.get_type::<PlanetmillError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("InstabilityError", py.get_type::<InstabilityError>())?;
    m.add("StateError", py.get_type::<StateError>())?;
    m.add("SERIES_NAMES", SERIES_NAMES.to_vec())?;
    m.add("SINKS", crate::energy::Term::SINK_NAMES.to_vec())?;
    m.add("ACCURATE_DT", crate::config::ACCURATE_DT)?;
    m.add("LANES", crate::lanes::LANES)?;
    m.add("MAX_LANE_BALLS", crate::lanes::MAX_LANE_BALLS)?;
    Ok(())
}
