//! planetmill: a discrete-element simulator of planetary ball mills.
//!
//! The modules mirror the physics: [`kinematics`] (the bowl's path and spin), [`walls`] (the
//! cylinder and planes in the bowl frame), [`contact`] (the contact laws, composed of
//! sub-models: PFC's linear law with slip and dashpots, and Hertz–Mindlin), [`integrator`]
//! (leapfrog and local damping), [`energy`] (the ledger), [`neighbors`], [`impacts`] and
//! [`monitor`]; [`mill`] runs the step loop and [`batch`] many mills at once. The model is stated in `docs/model.md`.
//!
//! ```
//! use planetmill::{Mill, MillConfig, Term};
//! let cfg = MillConfig { speed_rpm: 300.0, settle_seconds: 0.02, ..MillConfig::default() };
//! let mut mill = Mill::new(cfg).unwrap();
//! mill.run(0.001, 1e-4).unwrap();
//! let ledger = mill.ledger();
//! assert!(ledger.residual().abs() <= 0.01 * ledger[Term::WallWork].abs() + 1e-9);
//! ```

pub mod batch;
pub mod config;
pub mod contact;
pub mod energy;
pub mod error;
pub mod f64x4;
pub mod impacts;
pub mod integrator;
pub mod kinematics;
pub mod lanes;
pub mod math;
pub mod mill;
pub mod monitor;
pub mod neighbors;
pub mod packing;
mod step;
pub mod walls;

#[cfg(feature = "python")]
mod python;

pub use config::{CoulombNormal, DashpotMode, KinematicsReading, MillConfig, ShearHistory, TangentialSpring};
pub use energy::{EnergyLedger, Term, Terms};
pub use error::{Error, Result};
pub use lanes::{allow_lanes, uses_lanes};
pub use mill::{Mill, MillState};
pub use step::{allow_avx2, uses_avx2};
