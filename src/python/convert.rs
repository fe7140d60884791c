//! Conversions between Python objects and the core's types.

use super::ConfigError;
use crate::config::{DashpotMode, KinematicsReading, MillConfig};
use crate::energy::EnergyLedger;
use crate::error::Error;
use crate::impacts::ContactHistory;
use crate::math::Vec3;
use crate::mill::MillState;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The names of every setting, in the order of `config_to_dict`.
pub const CONFIG_KEYS: [&str; 35] = [
    "bowl_radius",
    "bowl_height",
    "disc_radius",
    "speed_ratio",
    "kinematics",
    "speed_rpm",
    "ramp_seconds",
    "n_balls",
    "ball_radius",
    "ball_density",
    "ball_kn",
    "ball_ks",
    "wall_kn",
    "wall_ks",
    "ball_friction",
    "wall_friction",
    "local_damping",
    "viscous_normal",
    "viscous_shear",
    "dashpot_mode",
    "gravity",
    "dt",
    "settle_seconds",
    "seed",
    "neighbor_skin",
    "max_overlap_fraction",
    "liner_friction",
    "liner_viscous",
    "rolling_friction",
    "air_drag_cd",
    "air_density",
    "charge_damping",
    "keep_impact_log",
    "record_balls",
    "sample_interval",
];

fn type_error(key: &str, value: &Bound<'_, PyAny>, allowed: &str) -> PyErr {
    let shown = value.repr().map(|r| r.to_string()).unwrap_or_else(|_| "?".into());
    ConfigError::new_err(format!("invalid config: {key} = {shown}: {allowed}"))
}

fn number(key: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    if value.is_instance_of::<pyo3::types::PyBool>() {
        return Err(type_error(key, value, "a number"));
    }
    value.extract::<f64>().map_err(|_| type_error(key, value, "a number"))
}

fn integer(key: &str, value: &Bound<'_, PyAny>, allowed: &str) -> PyResult<i64> {
    if value.is_instance_of::<pyo3::types::PyBool>() {
        return Err(type_error(key, value, allowed));
    }
    if let Ok(i) = value.extract::<i64>() {
        return Ok(i);
    }
    // Accept whole floats such as 15.0 (TOML and JSON writers produce them).
    match value.extract::<f64>() {
        Ok(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => Ok(f as i64),
        _ => Err(type_error(key, value, allowed)),
    }
}

/// A config from a dict of settings; missing keys take the defaults. Keys that are not part of
/// the model (`keep_impact_log`, `record_balls`, `sample_interval`) are accepted and ignored
/// here; `run_many` reads the first two itself, a `Mill` takes them as attributes.
pub fn config_from_dict(d: &Bound<'_, PyDict>) -> PyResult<MillConfig> {
    let mut c = MillConfig::default();
    for (k, value) in d.iter() {
        let key: String = k.extract().map_err(|_| ConfigError::new_err("invalid config: setting names must be strings"))?;
        let optional = |value: &Bound<'_, PyAny>| -> PyResult<Option<f64>> {
            if value.is_none() { Ok(None) } else { number(&key, value).map(Some) }
        };
        match key.as_str() {
            "bowl_radius" => c.bowl_radius = number(&key, &value)?,
            "bowl_height" => c.bowl_height = number(&key, &value)?,
            "disc_radius" => c.disc_radius = number(&key, &value)?,
            "speed_ratio" => c.speed_ratio = number(&key, &value)?,
            "kinematics" => {
                let name: String = value.extract().map_err(|_| type_error(&key, &value, "'paper' or 'disc-relative'"))?;
                c.kinematics = KinematicsReading::parse(&name)?;
            }
            "speed_rpm" => c.speed_rpm = number(&key, &value)?,
            "ramp_seconds" => c.ramp_seconds = number(&key, &value)?,
            "n_balls" => {
                let n = integer(&key, &value, "a whole number >= 1")?;
                if n < 1 {
                    return Err(Error::config("n_balls", n, "a whole number >= 1").into());
                }
                c.n_balls = n as usize;
            }
            "ball_radius" => c.ball_radius = number(&key, &value)?,
            "ball_density" => c.ball_density = number(&key, &value)?,
            "ball_kn" => c.ball_kn = number(&key, &value)?,
            "ball_ks" => c.ball_ks = number(&key, &value)?,
            "wall_kn" => c.wall_kn = number(&key, &value)?,
            "wall_ks" => c.wall_ks = number(&key, &value)?,
            "ball_friction" => c.ball_friction = number(&key, &value)?,
            "wall_friction" => c.wall_friction = number(&key, &value)?,
            "local_damping" => c.local_damping = number(&key, &value)?,
            "viscous_normal" => c.viscous_normal = number(&key, &value)?,
            "viscous_shear" => c.viscous_shear = number(&key, &value)?,
            "dashpot_mode" => c.dashpot_mode = DashpotMode::from_code(integer(&key, &value, "one of 0, 1, 2, 3")?)?,
            "gravity" => c.gravity = number(&key, &value)?,
            "dt" => c.dt = number(&key, &value)?,
            "settle_seconds" => c.settle_seconds = number(&key, &value)?,
            "seed" => {
                let s = integer(&key, &value, "a whole number >= 0")?;
                if s < 0 {
                    return Err(Error::config("seed", s, "a whole number >= 0").into());
                }
                c.seed = s as u64;
            }
            "neighbor_skin" => c.neighbor_skin = number(&key, &value)?,
            "max_overlap_fraction" => c.max_overlap_fraction = number(&key, &value)?,
            "liner_friction" => c.liner_friction = optional(&value)?,
            "liner_viscous" => c.liner_viscous = optional(&value)?,
            "rolling_friction" => c.rolling_friction = number(&key, &value)?,
            "air_drag_cd" => c.air_drag_cd = number(&key, &value)?,
            "air_density" => c.air_density = number(&key, &value)?,
            "charge_damping" => c.charge_damping = number(&key, &value)?,
            "keep_impact_log" | "record_balls" | "sample_interval" => {}
            other => {
                return Err(ConfigError::new_err(format!(
                    "invalid config: unknown setting '{other}'; allowed: {}",
                    CONFIG_KEYS.join(", ")
                )));
            }
        }
    }
    Ok(c)
}

/// Every setting of `c` as a dict (the keys of [`CONFIG_KEYS`] that the core owns).
pub fn config_to_dict<'py>(py: Python<'py>, c: &MillConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("bowl_radius", c.bowl_radius)?;
    d.set_item("bowl_height", c.bowl_height)?;
    d.set_item("disc_radius", c.disc_radius)?;
    d.set_item("speed_ratio", c.speed_ratio)?;
    d.set_item("kinematics", c.kinematics.name())?;
    d.set_item("speed_rpm", c.speed_rpm)?;
    d.set_item("ramp_seconds", c.ramp_seconds)?;
    d.set_item("n_balls", c.n_balls)?;
    d.set_item("ball_radius", c.ball_radius)?;
    d.set_item("ball_density", c.ball_density)?;
    d.set_item("ball_kn", c.ball_kn)?;
    d.set_item("ball_ks", c.ball_ks)?;
    d.set_item("wall_kn", c.wall_kn)?;
    d.set_item("wall_ks", c.wall_ks)?;
    d.set_item("ball_friction", c.ball_friction)?;
    d.set_item("wall_friction", c.wall_friction)?;
    d.set_item("local_damping", c.local_damping)?;
    d.set_item("viscous_normal", c.viscous_normal)?;
    d.set_item("viscous_shear", c.viscous_shear)?;
    d.set_item("dashpot_mode", c.dashpot_mode as i64)?;
    d.set_item("gravity", c.gravity)?;
    d.set_item("dt", c.dt)?;
    d.set_item("settle_seconds", c.settle_seconds)?;
    d.set_item("seed", c.seed)?;
    d.set_item("neighbor_skin", c.neighbor_skin)?;
    d.set_item("max_overlap_fraction", c.max_overlap_fraction)?;
    d.set_item("liner_friction", c.liner_friction)?;
    d.set_item("liner_viscous", c.liner_viscous)?;
    d.set_item("rolling_friction", c.rolling_friction)?;
    d.set_item("air_drag_cd", c.air_drag_cd)?;
    d.set_item("air_density", c.air_density)?;
    d.set_item("charge_damping", c.charge_damping)?;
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
    let item = d.get_item(key)?.ok_or_else(|| super::StateError::new_err(format!("invalid state: missing '{key}'")))?;
    let arr: PyReadonlyArray2<'_, f64> = item
        .extract()
        .map_err(|_| super::StateError::new_err(format!("invalid state: '{key}' must be a float64 array of shape (N, 3)")))?;
    let shape = arr.shape();
    if shape[1] != 3 {
        return Err(super::StateError::new_err(format!(
            "invalid state: '{key}' must have shape (N, 3), got ({}, {})",
            shape[0], shape[1]
        )));
    }
    let a = arr.as_array();
    Ok(a.rows().into_iter().map(|r| Vec3::new(r[0], r[1], r[2])).collect())
}

fn floats_from(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<f64>> {
    let item = d.get_item(key)?.ok_or_else(|| super::StateError::new_err(format!("invalid state: missing '{key}'")))?;
    let arr: PyReadonlyArray1<'_, f64> = item
        .extract()
        .map_err(|_| super::StateError::new_err(format!("invalid state: '{key}' must be a 1-D float64 array")))?;
    Ok(arr.as_array().to_vec())
}

/// Number of floats per contact history row: shear (3), active, t_start, approach speed, peak
/// force, dissipated.
const HISTORY_WIDTH: usize = 8;

fn history_row(h: &ContactHistory) -> [f64; HISTORY_WIDTH] {
    [h.shear.x, h.shear.y, h.shear.z, h.active as u8 as f64, h.t_start, h.approach_speed, h.peak_force, h.dissipated]
}

fn history_from(row: &[f64]) -> ContactHistory {
    ContactHistory {
        shear: Vec3::new(row[0], row[1], row[2]),
        active: row[3] != 0.0,
        t_start: row[4],
        approach_speed: row[5],
        peak_force: row[6],
        dissipated: row[7],
    }
}

/// The state as a dict of arrays: `positions`, `velocities`, `spins` (N, 3); `pair_index`
/// (P, 2) int64; `pair_history` (P, 8); `wall_history` (3N, 8); `ledger` (13,); `step_index`;
/// `milling`.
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
    let err = |e: numpy::ndarray::ShapeError| super::StateError::new_err(e.to_string());
    d.set_item("pair_index", numpy::ndarray::Array2::from_shape_vec((p, 2), index).map_err(err)?.into_pyarray(py))?;
    d.set_item(
        "pair_history",
        numpy::ndarray::Array2::from_shape_vec((p, HISTORY_WIDTH), pair_hist).map_err(err)?.into_pyarray(py),
    )?;
    d.set_item(
        "wall_history",
        numpy::ndarray::Array2::from_shape_vec((s.wall_contacts.len(), HISTORY_WIDTH), wall_hist)
            .map_err(err)?
            .into_pyarray(py),
    )?;
    d.set_item("ledger", s.ledger.values().to_vec().into_pyarray(py))?;
    Ok(d)
}

/// The inverse of [`state_to_dict`]; every field is checked for presence, dtype and shape.
pub fn state_from_dict(d: &Bound<'_, PyDict>) -> PyResult<MillState> {
    let bad = |m: String| super::StateError::new_err(format!("invalid state: {m}"));
    let get = |key: &str| d.get_item(key)?.ok_or_else(|| bad(format!("missing '{key}'")));
    let step_index: i64 = get("step_index")?.extract().map_err(|_| bad("'step_index' must be an integer".into()))?;
    let milling: bool = get("milling")?.extract().map_err(|_| bad("'milling' must be a bool".into()))?;
    let rows = |key: &str, width: usize| -> PyResult<Vec<Vec<f64>>> {
        let item = get(key)?;
        let arr: PyReadonlyArray2<'_, f64> =
            item.extract().map_err(|_| bad(format!("'{key}' must be a float64 array of shape (K, {width})")))?;
        if arr.shape()[1] != width {
            return Err(bad(format!("'{key}' must have {width} columns, got {}", arr.shape()[1])));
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
    let ledger = EnergyLedger::from_values(
        l.as_slice()
            .try_into()
            .map_err(|_| bad(format!("'ledger' must have {} entries, got {}", EnergyLedger::NAMES.len(), l.len())))?,
    );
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
