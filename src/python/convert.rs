//! Conversions between Python objects and the core's types.

use crate::config::{MillConfig, Value};
use crate::energy::EnergyLedger;
use crate::error::Error;
use crate::impacts::ContactHistory;
use crate::math::Vec3;
use crate::mill::MillState;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Keys a config dict may carry beside the settings: `run_many` reads the first two itself, a
/// `Mill` takes them as attributes; `config_from_dict` ignores them.
pub const RUN_FLAGS: [&str; 3] = ["keep_impact_log", "record_balls", "sample_interval"];

/// A Python object as a setting's value (bools are no numbers here: `True` balls is a mistake).
fn value_of(v: &Bound<'_, PyAny>) -> Value {
    if v.is_none() {
        Value::Unset
    } else if v.is_instance_of::<pyo3::types::PyBool>() {
        Value::Other(v.repr().map(|r| r.to_string()).unwrap_or_else(|_| "?".into()))
    } else if let Ok(i) = v.extract::<i64>() {
        Value::Int(i)
    } else if let Ok(x) = v.extract::<f64>() {
        Value::Float(x)
    } else if let Ok(s) = v.extract::<String>() {
        Value::Text(s)
    } else {
        Value::Other(v.repr().map(|r| r.to_string()).unwrap_or_else(|_| "?".into()))
    }
}

/// A setting's value as a Python object.
pub fn value_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Float(x) => x.into_pyobject(py)?.into_any(),
        Value::Int(i) => i.into_pyobject(py)?.into_any(),
        Value::Text(s) | Value::Other(s) => s.into_pyobject(py)?.into_any(),
        Value::Unset => py.None().into_bound(py),
    })
}

/// A config from a dict of settings; missing keys take the defaults, keys of [`RUN_FLAGS`] are
/// ignored. Names and types are checked here, ranges where the config is used
/// ([`MillConfig::validate`], called once by every constructor of a mill).
/// A config may also be given as a `planetmill.MillConfig` (anything with a `core_dict()`).
pub fn config_from_dict(config: &Bound<'_, PyAny>) -> PyResult<MillConfig> {
    let owned;
    let d = match config.cast::<PyDict>() {
        Ok(d) => d,
        Err(_) => {
            let shown = || config.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
            let not_a_config = || Error::config("config", shown(), "a dict of settings or a planetmill.MillConfig");
            owned = config.call_method0("core_dict").map_err(|_| not_a_config())?;
            owned.cast::<PyDict>().map_err(|_| not_a_config())?
        }
    };
    let mut c = MillConfig::default();
    for (k, value) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| Error::config("config", k.repr().map(|r| r.to_string()).unwrap_or_default(), "setting names must be strings"))?;
        if !RUN_FLAGS.contains(&key.as_str()) {
            c.set(&key, &value_of(&value))?;
        }
    }
    Ok(c)
}

/// Every setting of `c` as a dict (the keys of [`MillConfig::NAMES`]).
pub fn config_to_dict<'py>(py: Python<'py>, c: &MillConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, v) in c.values() {
        d.set_item(name, value_to_py(py, &v)?)?;
    }
    Ok(d)
}

/// The ledger as a dict, with `residual` and `dissipated` added.
pub fn ledger_to_dict<'py>(py: Python<'py>, l: &EnergyLedger) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in EnergyLedger::NAMES.iter().zip(l.values()) {
        d.set_item(*k, v)?;
    }
    d.set_item("residual", l.residual())?;
    d.set_item("dissipated", l.dissipated())?;
    Ok(d)
}

/// An (N, 3) float64 array of vectors.
pub fn vec3_array<'py>(py: Python<'py>, v: &[Vec3]) -> Bound<'py, PyAny> {
    let flat: Vec<f64> = v.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    let n = v.len();
    numpy::ndarray::Array2::from_shape_vec((n, 3), flat).expect("n x 3 elements").into_pyarray(py).into_any()
}

fn vec3_from(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<Vec3>> {
    let item = d.get_item(key)?.ok_or_else(|| PyErr::from(Error::State(format!("missing '{key}'"))))?;
    let arr: PyReadonlyArray2<'_, f64> =
        item.extract().map_err(|_| PyErr::from(Error::State(format!("'{key}' must be a float64 array of shape (N, 3)"))))?;
    let shape = arr.shape();
    if shape[1] != 3 {
        return Err(PyErr::from(Error::State(format!("'{key}' must have shape (N, 3), got ({}, {})", shape[0], shape[1]))));
    }
    let a = arr.as_array();
    Ok(a.rows().into_iter().map(|r| Vec3::new(r[0], r[1], r[2])).collect())
}

fn floats_from(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<f64>> {
    let item = d.get_item(key)?.ok_or_else(|| PyErr::from(Error::State(format!("missing '{key}'"))))?;
    let arr: PyReadonlyArray1<'_, f64> =
        item.extract().map_err(|_| PyErr::from(Error::State(format!("'{key}' must be a 1-D float64 array"))))?;
    Ok(arr.as_array().to_vec())
}

/// Number of floats per contact history row: shear (3), active, t_start, approach speed, peak
/// force, dissipated, shear compliance.
const HISTORY_WIDTH: usize = 9;
/// The width of a row saved before the shear compliance existed (its first 8 columns).
const HISTORY_WIDTH_BEFORE_COMPLIANCE: usize = 8;

fn history_row(h: &ContactHistory) -> [f64; HISTORY_WIDTH] {
    [h.shear.x, h.shear.y, h.shear.z, h.active as u8 as f64, h.t_start, h.approach_speed, h.peak_force, h.dissipated, h.shear_compliance]
}

/// A history from its row; an 8-column row (saved before the compliance existed) leaves an
/// open contact's compliance NaN, which the restore takes from the contact's overlap.
fn history_from(row: &[f64]) -> ContactHistory {
    let active = row[3] != 0.0;
    let shear_compliance = match row.get(8) {
        Some(c) => *c,
        None if active => f64::NAN,
        None => 0.0,
    };
    ContactHistory {
        shear: Vec3::new(row[0], row[1], row[2]),
        active,
        t_start: row[4],
        approach_speed: row[5],
        peak_force: row[6],
        dissipated: row[7],
        shear_compliance,
    }
}

/// The state as a dict of arrays: `positions`, `velocities`, `spins` (N, 3); `pair_index`
/// (P, 2) int64; `pair_history` (P, 9); `wall_history` (3N, 9); `ledger` (14,); `step_index`;
/// `milling`. [`state_from_dict`] also reads the states saved before the shear compliance
/// (histories of 8 columns) and the shear-stiffness term (a ledger of 13) existed.
pub fn state_to_dict<'py>(py: Python<'py>, s: &MillState) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step_index", s.step_index)?;
    d.set_item("milling", s.milling)?;
    d.set_item("positions", vec3_array(py, &s.positions))?;
    d.set_item("velocities", vec3_array(py, &s.velocities))?;
    d.set_item("spins", vec3_array(py, &s.spins))?;
    let p = s.pair_contacts.len();
    let index: Vec<i64> = s.pair_contacts.iter().flat_map(|(i, j, _)| [*i as i64, *j as i64]).collect();
    let pair_hist: Vec<f64> = s.pair_contacts.iter().flat_map(|(_, _, h)| history_row(h)).collect();
    let wall_hist: Vec<f64> = s.wall_contacts.iter().flat_map(history_row).collect();
    let err = |e: numpy::ndarray::ShapeError| PyErr::from(Error::State(e.to_string()));
    d.set_item("pair_index", numpy::ndarray::Array2::from_shape_vec((p, 2), index).map_err(err)?.into_pyarray(py))?;
    d.set_item("pair_history", numpy::ndarray::Array2::from_shape_vec((p, HISTORY_WIDTH), pair_hist).map_err(err)?.into_pyarray(py))?;
    d.set_item(
        "wall_history",
        numpy::ndarray::Array2::from_shape_vec((s.wall_contacts.len(), HISTORY_WIDTH), wall_hist).map_err(err)?.into_pyarray(py),
    )?;
    d.set_item("ledger", s.ledger.values().to_vec().into_pyarray(py))?;
    Ok(d)
}

/// The inverse of [`state_to_dict`]; every field is checked for presence, dtype and shape.
pub fn state_from_dict(d: &Bound<'_, PyDict>) -> PyResult<MillState> {
    let bad = |m: String| PyErr::from(Error::State(m));
    let get = |key: &str| d.get_item(key)?.ok_or_else(|| bad(format!("missing '{key}'")));
    let step_index: i64 = get("step_index")?.extract().map_err(|_| bad("'step_index' must be an integer".into()))?;
    let milling: bool = get("milling")?.extract().map_err(|_| bad("'milling' must be a bool".into()))?;
    let rows = |key: &str, width: usize| -> PyResult<Vec<Vec<f64>>> {
        let item = get(key)?;
        let arr: PyReadonlyArray2<'_, f64> =
            item.extract().map_err(|_| bad(format!("'{key}' must be a float64 array of shape (K, {width})")))?;
        let columns = arr.shape()[1];
        if columns != width && columns != HISTORY_WIDTH_BEFORE_COMPLIANCE {
            return Err(bad(format!(
                "'{key}' must have {width} columns ({HISTORY_WIDTH_BEFORE_COMPLIANCE} in states saved before the shear compliance), got {columns}"
            )));
        }
        Ok(arr.as_array().rows().into_iter().map(|r| r.to_vec()).collect())
    };
    let index_item = get("pair_index")?;
    let index: PyReadonlyArray2<'_, i64> =
        index_item.extract().map_err(|_| bad("'pair_index' must be an int64 array of shape (P, 2)".into()))?;
    if index.shape()[1] != 2 {
        return Err(bad("'pair_index' must have shape (P, 2)".into()));
    }
    let pair_rows = rows("pair_history", HISTORY_WIDTH)?;
    if pair_rows.len() != index.shape()[0] {
        return Err(bad("'pair_index' and 'pair_history' must have the same number of rows".into()));
    }
    let mut pair_contacts = Vec::with_capacity(pair_rows.len());
    for (ij, row) in index.as_array().rows().into_iter().zip(&pair_rows) {
        if ij[0] < 0 || ij[1] < 0 || ij[0] > u32::MAX as i64 || ij[1] > u32::MAX as i64 {
            return Err(bad("'pair_index' entries must be ball indices".into()));
        }
        pair_contacts.push((ij[0] as u32, ij[1] as u32, history_from(row)));
    }
    let wall_contacts = rows("wall_history", HISTORY_WIDTH)?.iter().map(|r| history_from(r)).collect();
    let l = floats_from(d, "ledger")?;
    let ledger = EnergyLedger::from_saved(&l).ok_or_else(|| {
        bad(format!(
            "'ledger' must have {} entries ({} in states saved before the shear-stiffness term), got {}",
            EnergyLedger::LEN,
            EnergyLedger::LEN_BEFORE_SHEAR_STIFFNESS,
            l.len()
        ))
    })?;
    Ok(MillState {
        step_index,
        positions: vec3_from(d, "positions")?,
        velocities: vec3_from(d, "velocities")?,
        spins: vec3_from(d, "spins")?,
        pair_contacts,
        wall_contacts,
        ledger,
        milling,
    })
}
