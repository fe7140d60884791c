//! The model's settings: the mill, the balls, the contact law, damping, time step and the optional
//! extra effects. Defaults reproduce the seed paper (Guzman et al., Table 1 and 2) at 400 r/min.

use crate::contact::HertzMindlinLaw;
pub use crate::contact::damping::HertzDamping;
use crate::contact::material::HertzPair;
use crate::error::{Error, Result};

pub use crate::contact::material::{dashpot_coefficient, series_stiffness};

/// Which contact law the mill runs: generated with the others from the one list of laws,
/// `contact_laws!` in src/contact/mod.rs.
pub use crate::contact::ContactLawKind;

/// How the manufacturer's speed ratio 1 : -1.82 is read (SPEC §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KinematicsReading {
    /// The paper's PFC model: the bowl is translated on the disc circle and spun at
    /// `-ratio * w` in the inertial frame (the default).
    Paper,
    /// The ratio is relative to the disc: absolute bowl spin `(1 - ratio) * w`.
    DiscRelative,
}

impl KinematicsReading {
    /// Parse `"paper"` or `"disc-relative"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::Paper),
            "disc-relative" | "disc_relative" => Ok(Self::DiscRelative),
            _ => Err(Error::config("kinematics", name, "one of 'paper', 'disc-relative'")),
        }
    }

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::DiscRelative => "disc-relative",
        }
    }
}

/// Which normal force caps the shear force in the Coulomb slip rule (SPEC §4; docs/peer.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoulombNormal {
    /// mu F_n,spring: the spring part of the normal force (PFC's rule, the paper's; the default).
    Spring,
    /// mu |F_n,spring + F_n,dashpot|: the total normal force, dashpot included (LIGGGHTS' rule).
    Total,
}

impl CoulombNormal {
    /// Parse `"spring"` or `"total"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "spring" => Ok(Self::Spring),
            "total" => Ok(Self::Total),
            _ => Err(Error::config("coulomb_normal", name, "one of 'spring', 'total'")),
        }
    }

    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Spring => "spring",
            Self::Total => "total",
        }
    }
}

/// How a contact's stored shear force follows its normal when the normal turns (SPEC §4;
/// docs/peer.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShearHistory {
    /// Projected onto the new tangent plane and rescaled to its old magnitude (PFC's rotation;
    /// the default).
    Rotate,
    /// Projected onto the new tangent plane only, so it shrinks as the normal turns (LIGGGHTS'
    /// `tangential history`).
    Project,
}

impl ShearHistory {
    /// Parse `"rotate"` or `"project"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "rotate" => Ok(Self::Rotate),
            "project" => Ok(Self::Project),
            _ => Err(Error::config("shear_history", name, "one of 'rotate', 'project'")),
        }
    }

    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rotate => "rotate",
            Self::Project => "project",
        }
    }
}

/// How a shear spring whose stiffness follows the overlap (Hertz–Mindlin's k_t = 8 G*
/// sqrt(R* delta)) turns the contact's tangential displacement into a force (docs/model.md §4b;
/// docs/peer.md). Under a constant k_t (the linear law) the two are one spring: the setting
/// changes nothing there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TangentialSpring {
    /// F_t += -k_t(delta) d xi: each step's displacement is loaded at that step's stiffness and
    /// the stored force is kept as k_t moves (the incremental Mindlin form; the default).
    Incremental,
    /// F_t = -k_t(delta) xi: the accumulated displacement xi is loaded at the current stiffness,
    /// so at a fixed xi the force follows sqrt(delta) (LIGGGHTS' `tangential history`).
    Total,
}

impl TangentialSpring {
    /// Parse `"incremental"` or `"total"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "incremental" => Ok(Self::Incremental),
            "total" => Ok(Self::Total),
            _ => Err(Error::config("tangential_spring", name, "one of 'incremental', 'total'")),
        }
    }

    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Incremental => "incremental",
            Self::Total => "total",
        }
    }
}

/// PFC's `dp_mode`: which parts of the contact dashpots are active (SPEC §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DashpotMode {
    /// 0: full normal and shear dashpots (PFC's default; the normal force may turn tensile).
    Full = 0,
    /// 1: the normal dashpot may not make the total normal force tensile.
    NoTension = 1,
    /// 2: the shear dashpot is off while the contact slides.
    NoShearWhileSliding = 2,
    /// 3: both 1 and 2.
    NoTensionNoShearWhileSliding = 3,
}

impl DashpotMode {
    /// From PFC's integer code 0..=3.
    pub fn from_code(code: i64) -> Result<Self> {
        match code {
            0 => Ok(Self::Full),
            1 => Ok(Self::NoTension),
            2 => Ok(Self::NoShearWhileSliding),
            3 => Ok(Self::NoTensionNoShearWhileSliding),
            _ => Err(Error::config("dashpot_mode", code, "one of 0, 1, 2, 3 (PFC dp_mode)")),
        }
    }

    /// Whether the total normal force is kept compressive.
    pub fn limits_tension(self) -> bool {
        matches!(self, Self::NoTension | Self::NoTensionNoShearWhileSliding)
    }

    /// Whether the shear dashpot is switched off while sliding.
    pub fn drops_shear_while_sliding(self) -> bool {
        matches!(self, Self::NoShearWhileSliding | Self::NoTensionNoShearWhileSliding)
    }
}

/// A setting's value as it crosses a boundary (a config file, a Python dict): the binding turns
/// its objects into these, [`MillConfig::set`] turns them into the typed field.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A real number.
    Float(f64),
    /// A whole number.
    Int(i64),
    /// A name.
    Text(String),
    /// Unset (Python's None): the setting's default rule applies.
    Unset,
    /// Anything else, shown as given (e.g. a bool), refused by every setting.
    Other(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Float(x) => write!(f, "{x}"),
            Value::Int(i) => write!(f, "{i}"),
            Value::Text(s) => write!(f, "'{s}'"),
            Value::Unset => write!(f, "None"),
            Value::Other(s) => write!(f, "{s}"),
        }
    }
}

/// The type of one setting: how it is read from a [`Value`], shown, and named in the schema.
pub trait Setting: Sized {
    /// The type's name in the schema (Python's spelling).
    const TYPE: &'static str;
    /// What a value of this type may be, for the error of a wrong type.
    const EXPECTED: &'static str;
    /// The value, for a dict or the schema's default.
    fn to_value(&self) -> Value;
    /// The field from a value, or the error naming `field`.
    fn from_value(field: &str, v: &Value) -> Result<Self>;
    /// The number to range-check, if any (None for names and unset options).
    fn number(&self) -> Option<f64>;
}

fn wrong_type<T: Setting>(field: &str, v: &Value) -> Error {
    Error::config(field, v, T::EXPECTED)
}

fn whole(v: &Value) -> Option<i64> {
    match *v {
        Value::Int(i) => Some(i),
        // Whole floats such as 15.0 (TOML and JSON writers produce them).
        Value::Float(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => Some(f as i64),
        _ => None,
    }
}

impl Setting for f64 {
    const TYPE: &'static str = "float";
    const EXPECTED: &'static str = "a number";
    fn to_value(&self) -> Value {
        Value::Float(*self)
    }
    fn from_value(field: &str, v: &Value) -> Result<Self> {
        match *v {
            Value::Float(x) => Ok(x),
            Value::Int(i) => Ok(i as f64),
            _ => Err(wrong_type::<Self>(field, v)),
        }
    }
    fn number(&self) -> Option<f64> {
        Some(*self)
    }
}

impl Setting for Option<f64> {
    const TYPE: &'static str = "float | None";
    const EXPECTED: &'static str = "a number, or None for unset";
    fn to_value(&self) -> Value {
        self.map_or(Value::Unset, Value::Float)
    }
    fn from_value(field: &str, v: &Value) -> Result<Self> {
        match v {
            Value::Unset => Ok(None),
            other => f64::from_value(field, other).map(Some).map_err(|_| wrong_type::<Self>(field, v)),
        }
    }
    fn number(&self) -> Option<f64> {
        *self
    }
}

impl Setting for usize {
    const TYPE: &'static str = "int";
    const EXPECTED: &'static str = "a whole number >= 1";
    fn to_value(&self) -> Value {
        Value::Int(*self as i64)
    }
    fn from_value(field: &str, v: &Value) -> Result<Self> {
        match whole(v) {
            Some(i) if i >= 1 => Ok(i as usize),
            Some(i) => Err(Error::config(field, i, Self::EXPECTED)),
            None => Err(wrong_type::<Self>(field, v)),
        }
    }
    fn number(&self) -> Option<f64> {
        None
    }
}

impl Setting for u64 {
    const TYPE: &'static str = "int";
    const EXPECTED: &'static str = "a whole number >= 0";
    fn to_value(&self) -> Value {
        Value::Int(*self as i64)
    }
    fn from_value(field: &str, v: &Value) -> Result<Self> {
        match whole(v) {
            Some(i) if i >= 0 => Ok(i as u64),
            Some(i) => Err(Error::config(field, i, Self::EXPECTED)),
            None => Err(wrong_type::<Self>(field, v)),
        }
    }
    fn number(&self) -> Option<f64> {
        None
    }
}

/// A setting named by a word (`name()` / `parse()`), written as a TOML or Python string.
macro_rules! named_setting {
    ($($ty:ty => $expected:expr),* $(,)?) => {$(
        impl Setting for $ty {
            const TYPE: &'static str = "str";
            const EXPECTED: &'static str = $expected;
            fn to_value(&self) -> Value {
                Value::Text(self.name().to_string())
            }
            fn from_value(field: &str, v: &Value) -> Result<Self> {
                match v {
                    Value::Text(name) => Self::parse(name),
                    _ => Err(wrong_type::<Self>(field, v)),
                }
            }
            fn number(&self) -> Option<f64> {
                None
            }
        }
    )*};
}

named_setting! {
    KinematicsReading => "'paper' or 'disc-relative'",
    CoulombNormal => "'spring' or 'total'",
    ShearHistory => "'rotate' or 'project'",
    TangentialSpring => "'incremental' or 'total'",
    ContactLawKind => ContactLawKind::EXPECTED,
    HertzDamping => "'exact' or 'liggghts'",
}

impl Setting for DashpotMode {
    const TYPE: &'static str = "int";
    const EXPECTED: &'static str = "one of 0, 1, 2, 3";
    fn to_value(&self) -> Value {
        Value::Int(*self as i64)
    }
    fn from_value(field: &str, v: &Value) -> Result<Self> {
        whole(v).map_or_else(|| Err(wrong_type::<Self>(field, v)), Self::from_code)
    }
    fn number(&self) -> Option<f64> {
        None
    }
}

/// The range check of one setting, applied by [`MillConfig::validate`]; checks that involve
/// several settings (the charge fits the bowl, dt below the stability limit) follow it there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Range {
    /// A finite number > 0.
    Positive,
    /// A finite number >= 0.
    NonNegative,
    /// 0 <= x < 1.
    Fraction,
    /// The type allows only valid values (names, modes, seeds).
    Any,
    /// The number of balls: 1 to [`MAX_BALLS`], filling at most 55 % of the bowl.
    Count,
    /// The time step: > 0 and at most [`MillConfig::critical_dt`]; unset: the recommended step.
    Step,
    /// A Poisson's ratio: 0 <= x < 0.5.
    Poisson,
    /// A coefficient of restitution: 0 < e <= 1.
    Restitution,
    /// The bowl-to-disc speed ratio: 0 to [`MAX_SPEED_RATIO`].
    SpeedRatio,
    /// Gravity: 0 to [`MAX_GRAVITY`] [m/s^2].
    Gravity,
    /// The charge's damping rate: 0 to [`MAX_CHARGE_DAMPING`] [1/s].
    DampingRate,
}

impl Range {
    /// The allowed values, in words (the schema's `range`).
    pub fn describe(self, type_name: &str, expected: &str) -> String {
        match self {
            Range::Positive => "> 0".into(),
            Range::NonNegative => ">= 0".into(),
            Range::Fraction => "0 <= x < 1".into(),
            Range::Any => match type_name {
                "str" => expected.into(),
                _ => "".into(),
            },
            Range::Count => format!("1 to {MAX_BALLS}, filling at most 55 % of the bowl volume"),
            Range::Step => "> 0 and <= critical_dt (the stability limit); unset: recommended_dt".into(),
            Range::Poisson => "0 <= x < 0.5".into(),
            Range::Restitution => "0 < e <= 1".into(),
            Range::SpeedRatio | Range::Gravity | Range::DampingRate => format!("0 to {}", self.cap()),
        }
    }

    /// The largest value of a capped range (infinity for the others).
    fn cap(self) -> f64 {
        match self {
            Range::SpeedRatio => MAX_SPEED_RATIO,
            Range::Gravity => MAX_GRAVITY,
            Range::DampingRate => MAX_CHARGE_DAMPING,
            _ => f64::INFINITY,
        }
    }

    fn check(self, field: &str, v: f64) -> Result<()> {
        let allowed = match self {
            Range::Any | Range::Count => return Ok(()),
            _ if !v.is_finite() => "a finite number".to_string(),
            Range::Positive | Range::Step if v > 0.0 => return Ok(()),
            Range::Positive | Range::Step => "a number > 0".to_string(),
            Range::NonNegative if v >= 0.0 => return Ok(()),
            Range::NonNegative => "a number >= 0".to_string(),
            Range::Fraction if (0.0..1.0).contains(&v) => return Ok(()),
            Range::Fraction => format!("0 <= {field} < 1"),
            Range::Poisson if (0.0..0.5).contains(&v) => return Ok(()),
            Range::Poisson => format!("0 <= {field} < 0.5"),
            Range::Restitution if v > 0.0 && v <= 1.0 => return Ok(()),
            Range::Restitution => format!("0 < {field} <= 1"),
            Range::SpeedRatio | Range::Gravity | Range::DampingRate if (0.0..=self.cap()).contains(&v) => return Ok(()),
            Range::SpeedRatio | Range::Gravity | Range::DampingRate => format!("a number from 0 to {}", self.cap()),
        };
        // 1e30 as 1e30, not as thirty-one digits.
        let shown = if v != 0.0 && !(1e-4..1e6).contains(&v.abs()) { format!("{v:e}") } else { v.to_string() };
        Err(Error::config(field, shown, &allowed))
    }
}

/// One setting as the schema describes it (`planetmill._core.config_schema()`).
#[derive(Clone, Debug, PartialEq)]
pub struct FieldSpec {
    /// The name, in config files, dicts and [`MillConfig`].
    pub name: &'static str,
    /// `float`, `int`, `str` or `float | None`.
    pub type_name: &'static str,
    /// The default ([`Value::Unset`] for an option that is off, and for dt: the recommended step).
    pub default: Value,
    /// SI unit, '' for dimensionless.
    pub unit: &'static str,
    /// The allowed values, in words.
    pub range: String,
    /// One line saying what it is.
    pub doc: &'static str,
}

/// The settings, written once: each line gives the field's doc, name, type, default, SI unit and
/// range, and the struct, its `Default`, the range checks, the schema and the conversion from and
/// to [`Value`]s are all generated from it.
macro_rules! config_fields {
    ($( #[doc = $doc:literal] $name:ident : $ty:ty = $default:expr, $unit:literal, $range:ident; )+) => {
        /// All settings of one simulation, SI units throughout. Defaults reproduce the seed paper.
        #[derive(Clone, Debug, PartialEq)]
        pub struct MillConfig {
            $( #[doc = $doc] pub $name: $ty, )+
        }

        impl Default for MillConfig {
            fn default() -> Self {
                Self { $( $name: $default, )+ }
            }
        }

        impl MillConfig {
            /// The names of every setting, in schema order.
            pub const NAMES: &'static [&'static str] = &[$( stringify!($name), )+];

            /// Every setting's name, type, default, unit, range and doc.
            pub fn schema() -> Vec<FieldSpec> {
                let d = Self::default();
                vec![$( FieldSpec {
                    name: stringify!($name),
                    type_name: <$ty as Setting>::TYPE,
                    default: d.$name.to_value(),
                    unit: $unit,
                    range: Range::$range.describe(<$ty as Setting>::TYPE, <$ty as Setting>::EXPECTED),
                    doc: $doc.trim(),
                }, )+]
            }

            /// Every setting by name, in schema order.
            pub fn values(&self) -> Vec<(&'static str, Value)> {
                vec![$( (stringify!($name), self.$name.to_value()), )+]
            }

            /// Set one setting by name; refuses an unknown name or a value of the wrong type
            /// (ranges are [`MillConfig::validate`]'s).
            pub fn set(&mut self, name: &str, v: &Value) -> Result<()> {
                match name {
                    $( stringify!($name) => self.$name = <$ty as Setting>::from_value(name, v)?, )+
                    other => return Err(Error::config(other, v, &format!("unknown setting '{other}'; allowed: {}", Self::NAMES.join(", ")))),
                }
                Ok(())
            }

            fn check_ranges(&self) -> Result<()> {
                $( if let Some(x) = self.$name.number() { Range::$range.check(stringify!($name), x)?; } )+
                Ok(())
            }
        }
    };
}

config_fields! {
    /// Bowl inner radius (74.5 mm diameter).
    bowl_radius: f64 = 0.074_5 / 2.0, "m", Positive;
    /// Bowl inner height, bottom to lid.
    bowl_height: f64 = 0.086_7, "m", Positive;
    /// Distance from the disc axis to the bowl axis, R.
    disc_radius: f64 = 0.062_5, "m", NonNegative;
    /// Magnitude of the bowl-to-disc speed ratio (the bowl turns opposite to the disc).
    speed_ratio: f64 = 1.82, "", SpeedRatio;
    /// Reading of the speed ratio: 'paper' (PFC model) or 'disc-relative' (docs/model.md §2).
    kinematics: KinematicsReading = KinematicsReading::Paper, "", Any;
    /// Disc speed n.
    speed_rpm: f64 = 400.0, "r/min", NonNegative;
    /// Linear ramp of the disc speed from 0 at the start of milling (0: full speed at once).
    ramp_seconds: f64 = 0.0, "s", NonNegative;
    /// Number of balls.
    n_balls: usize = 15, "", Count;
    /// Ball radius.
    ball_radius: f64 = 0.01, "m", Positive;
    /// Ball density (agate).
    ball_density: f64 = 2650.0, "kg/m^3", Positive;
    /// Per-entity normal stiffness of a ball (4 R_p E, paper Eq. 5).
    ball_kn: f64 = 2.8e9, "N/m", Positive;
    /// Per-entity shear stiffness of a ball (Ks = Kn).
    ball_ks: f64 = 2.8e9, "N/m", Positive;
    /// Per-entity normal stiffness of the walls.
    wall_kn: f64 = 2.8e9, "N/m", Positive;
    /// Per-entity shear stiffness of the walls.
    wall_ks: f64 = 2.8e9, "N/m", Positive;
    /// Ball friction coefficient; a contact uses the smaller of its two entities'.
    ball_friction: f64 = 0.3, "", NonNegative;
    /// Wall friction coefficient (agate liner).
    wall_friction: f64 = 0.3, "", NonNegative;
    /// PFC local damping coefficient alpha = L_d (paper Table 2).
    local_damping: f64 = 0.4, "", Fraction;
    /// Normal viscous critical-damping ratio V_dn (paper Table 2 at 400 r/min).
    viscous_normal: f64 = 0.6, "", NonNegative;
    /// Shear viscous critical-damping ratio V_ds.
    viscous_shear: f64 = 0.6, "", NonNegative;
    /// PFC dashpot mode dp_mode, 0..3 (docs/model.md §4, "Dashpot modes").
    dashpot_mode: DashpotMode = DashpotMode::Full, "", Any;
    /// Normal force of the Coulomb cap: 'spring' (mu F_n,spring, PFC and the paper) or 'total' (mu |spring + dashpot|, LIGGGHTS).
    coulomb_normal: CoulombNormal = CoulombNormal::Spring, "", Any;
    /// Stored shear force on a turning normal: 'rotate' (magnitude kept, PFC) or 'project' (projected only, LIGGGHTS).
    shear_history: ShearHistory = ShearHistory::Rotate, "", Any;
    /// Shear spring of a k_t that follows the overlap (hertz_mindlin): 'incremental' (F_t += -k_t(delta) d xi, the stored force kept as k_t moves; the default) or 'total' (F_t = -k_t(delta) xi, the force of a held displacement follows k_t; LIGGGHTS). The two are one spring under the linear law (constant k_t): accepted there, it changes nothing.
    tangential_spring: TangentialSpring = TangentialSpring::Incremental, "", Any;
    /// Contact law: 'linear' (PFC's, the paper's: ball_kn ... viscous_shear) or 'hertz_mindlin' (from the materials: *_young, *_poisson, *_restitution).
    contact_law: ContactLawKind = ContactLawKind::Linear, "", Any;
    /// Young's modulus of the balls (hertz_mindlin; agate, docs/model.md).
    ball_young: f64 = 70e9, "Pa", Positive;
    /// Poisson's ratio of the balls (hertz_mindlin).
    ball_poisson: f64 = 0.17, "", Poisson;
    /// Restitution of a ball-ball impact (hertz_mindlin; the dashpot is chosen to give it at every impact speed).
    ball_restitution: f64 = 0.8, "", Restitution;
    /// Young's modulus of the bowl's cylinder and bottom (hertz_mindlin).
    wall_young: f64 = 70e9, "Pa", Positive;
    /// Poisson's ratio of the bowl's cylinder and bottom (hertz_mindlin).
    wall_poisson: f64 = 0.17, "", Poisson;
    /// Restitution of a ball's impact on the cylinder or the bottom (hertz_mindlin).
    wall_restitution: f64 = 0.8, "", Restitution;
    /// Young's modulus of the lid (hertz_mindlin).
    lid_young: f64 = 70e9, "Pa", Positive;
    /// Poisson's ratio of the lid (hertz_mindlin).
    lid_poisson: f64 = 0.17, "", Poisson;
    /// Restitution of a ball's impact on the lid (hertz_mindlin).
    lid_restitution: f64 = 0.8, "", Restitution;
    /// Hertz dashpot from the restitution: 'exact' (gives the requested e) or 'liggghts' (LIGGGHTS' and EDEM's formula, exact for a linear spring only).
    hertz_damping: HertzDamping = HertzDamping::Exact, "", Any;
    /// Largest impact speed the Hertz time step is sized for (hertz_mindlin: the overlap it reaches sets the stiffness).
    hertz_impact_speed: f64 = 10.0, "m/s", Positive;
    /// Gravitational acceleration along -z, the bowl axis.
    gravity: f64 = 9.81, "m/s^2", Gravity;
    /// Time step; unset: the recommended step for these settings (MillConfig::recommended_dt).
    dt: Option<f64> = None, "s", Step;
    /// Settle time at rest under gravity before milling.
    settle_seconds: f64 = 0.3, "s", NonNegative;
    /// Settle ends early, before settle_seconds, once every ball's speed and spin x radius relative to the bowl stay below this for settle_rest_seconds (0: off, the full settle_seconds).
    settle_rest_speed: f64 = 0.0, "m/s", NonNegative;
    /// How long the charge must stay below settle_rest_speed for the settle to end early.
    settle_rest_seconds: f64 = 0.01, "s", NonNegative;
    /// Seed of the random ball placement.
    seed: u64 = 1, "", Any;
    /// Verlet skin added to the contact distance when listing neighbours (0: all pairs; results are bit-identical either way).
    neighbor_skin: f64 = 1e-3, "m", NonNegative;
    /// Overlap, as a share of the ball radius, above which the run is stopped as unstable.
    max_overlap_fraction: f64 = 0.5, "", Positive;
    /// Liner (ball-wall) friction coefficient used instead of min(ball, wall) when set (docs/model.md §8).
    liner_friction: Option<f64> = None, "", NonNegative;
    /// Liner (ball-wall) viscous damping ratio, normal and shear, used instead of V_dn/V_ds at ball-wall contacts when set.
    liner_viscous: Option<f64> = None, "", NonNegative;
    /// Rolling friction coefficient mu_r of the constant directional torque model (0: off).
    rolling_friction: f64 = 0.0, "", NonNegative;
    /// Quadratic air-drag coefficient C_d of a ball in the air that turns with the bowl (0: off).
    air_drag_cd: f64 = 0.0, "", NonNegative;
    /// Air density (20 °C).
    air_density: f64 = 1.204, "kg/m^3", NonNegative;
    /// Linear damping rate of ball motion relative to the bowl caused by the charge (0: off).
    charge_damping: f64 = 0.0, "1/s", DampingRate;
}

/// Largest charge: ~3 KB a ball, so ten million balls take ~30 GB, more than a workstation has;
/// refusing it up front turns an out-of-memory abort into a clear error.
pub const MAX_BALLS: usize = 10_000_000;

/// Largest ratio of bowl radius to ball radius (a million balls in one layer); beyond it the
/// placement grid alone would not fit in memory.
pub const MAX_BOWL_TO_BALL: f64 = 1000.0;

/// Largest default time step [s]. The time-step study (docs/validation.md, 'The time step chosen
/// on evidence') supports 3.5e-7 s: there the undamped mill's residual stays near 3e-3 of the wall
/// work and every observable agrees with a 40x finer step. It is not the default yet: the loop's
/// verdict tests have not been run on design runs at that step.
pub const ACCURATE_DT: f64 = 2.5e-7;

/// The leapfrog's stability limit for an oscillator of angular frequency `w` [rad/s] and damping
/// ratio `zeta`: 2 / w (sqrt(1 + zeta^2) - zeta) [s]. A huge damping ratio makes it inf - inf:
/// no step is stable then (0).
fn stable_step(w: f64, zeta: f64) -> f64 {
    let dt = 2.0 / w * ((1.0 + zeta * zeta).sqrt() - zeta);
    if dt.is_finite() { dt } else { 0.0 }
}

/// Steps in the shortest Hertz contact (at `hertz_impact_speed`) of the recommended step: the
/// study in docs/validation.md.
pub const HERTZ_STEPS_PER_CONTACT: f64 = 50.0;

/// Largest bowl-to-disc speed ratio: mills on the market run 1 to 3 (the paper's 1.82); 10
/// leaves room for studies, and beyond it the bowl's spin, not the disc, is the whole machine.
pub const MAX_SPEED_RATIO: f64 = 10.0;

/// Largest gravity [m/s^2]: 100 g, ten times the disc's centripetal pull at 400 r/min; more
/// is a typo (`1e9` crushes the charge into the floor and the settle blows up).
pub const MAX_GRAVITY: f64 = 1000.0;

/// Largest charge damping rate [1/s]: a relaxation time of 0.1 ms, far faster than a ball's
/// flight (~10 ms); the loop's candidate spans 0 to 100 1/s.
pub const MAX_CHARGE_DAMPING: f64 = 1e4;

/// Refuse a simulated duration or interval [s] that is not a finite number >= 0, naming `field`
/// (the one check of `seconds` and `sample_interval`; the binding and every run use it).
pub fn check_duration(field: &str, seconds: f64) -> Result<()> {
    Range::NonNegative.check(field, seconds)
}

impl MillConfig {
    /// Mass of one ball [kg].
    pub fn ball_mass(&self) -> f64 {
        self.ball_density * 4.0 / 3.0 * std::f64::consts::PI * self.ball_radius.powi(3)
    }

    /// Moment of inertia of one solid ball, 2/5 m r^2 [kg m^2].
    pub fn ball_inertia(&self) -> f64 {
        0.4 * self.ball_mass() * self.ball_radius * self.ball_radius
    }

    /// This config with the settings that the settle phase does not read (the disc is at rest
    /// until milling starts) set to fixed values: configs with equal keys settle alike, bit for
    /// bit.
    pub fn settle_key(&self) -> MillConfig {
        MillConfig { speed_rpm: 0.0, ramp_seconds: 0.0, ..self.resolved() }
    }

    /// The time step in use [s]: `dt` if set, else [`MillConfig::recommended_dt`].
    pub fn dt(&self) -> f64 {
        self.dt.unwrap_or_else(|| self.recommended_dt())
    }

    /// This config with `dt` set to the step in use, as it runs.
    pub fn resolved(&self) -> MillConfig {
        MillConfig { dt: Some(self.dt()), ..self.clone() }
    }

    /// Disc angular speed w at full speed [rad/s].
    pub fn omega_disc(&self) -> f64 {
        self.speed_rpm * 2.0 * std::f64::consts::PI / 60.0
    }

    /// Ball-wall friction coefficient in use.
    pub fn ball_wall_friction(&self) -> f64 {
        self.liner_friction.unwrap_or(self.ball_friction.min(self.wall_friction))
    }

    /// Largest stable time step of the leapfrog for the stiffest single contact mode [s]
    /// (the linear law's, or Hertz–Mindlin's at its largest overlap: see below).
    pub fn critical_dt(&self) -> f64 {
        self.contact_law.critical_dt(self)
    }

    /// The linear law's limit.
    ///
    /// The stiffest mode is the tangential spring of a stuck ball-ball contact, whose effective
    /// mass is m/7 (two solid spheres, each m * 2/7 in series): w_max = sqrt(7 k / m). With a
    /// dashpot of damping ratio zeta the explicit limit is 2 / w_max (sqrt(1 + zeta^2) - zeta).
    /// Several simultaneous contacts lower it further, so this is a necessary bound only.
    pub(crate) fn linear_critical_dt(&self) -> f64 {
        let m = self.ball_mass();
        let k_bb = series_stiffness(self.ball_kn, self.ball_kn).max(series_stiffness(self.ball_ks, self.ball_ks));
        let k_bw = series_stiffness(self.ball_kn, self.wall_kn).max(series_stiffness(self.ball_ks, self.wall_ks));
        // Stuck ball-ball shear mode: effective mass m/7, dashpot built on m_c = m/2.
        let beta_bb = self.viscous_normal.max(self.viscous_shear);
        let zeta_bb = beta_bb * (3.5f64).sqrt();
        let w_bb = (7.0 * k_bb / m).sqrt();
        // Stuck ball-wall shear mode: effective mass 2m/7, dashpot built on m_c = m.
        let beta_bw = self.liner_viscous.unwrap_or(beta_bb);
        let zeta_bw = beta_bw * (3.5f64).sqrt();
        let w_bw = (3.5 * k_bw / m).sqrt();
        stable_step(w_bb, zeta_bb).min(stable_step(w_bw, zeta_bw))
    }

    /// The Hertz–Mindlin law's limit: the stiffnesses grow as sqrt(delta), so the step is
    /// sized at the largest overlap an impact at `hertz_impact_speed` reaches, delta_max =
    /// (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5), in every kind of contact: the normal mode (tangent
    /// stiffness dF/d delta = 2 Y* sqrt(R* delta) on m*) and the stuck shear mode (k_t on m/7
    /// between balls, 2m/7 against a wall), each with its dashpot's damping ratio.
    pub(crate) fn hertz_critical_dt(&self) -> f64 {
        let m = self.ball_mass();
        let pairs = HertzPair::of(self);
        let no_tension = self.dashpot_mode.limits_tension();
        let mut dt = f64::INFINITY;
        for (p, mode_mass) in [(pairs.ball_ball, m / 7.0), (pairs.ball_wall, 2.0 * m / 7.0), (pairs.ball_lid, 2.0 * m / 7.0)] {
            let delta = p.largest_overlap(self.hertz_impact_speed);
            // An unreachable restitution is validate's error; the step is then moot.
            let a_n = p.damping(self.hertz_damping, no_tension).unwrap_or(0.0);
            let law = HertzMindlinLaw::of_pair(&p, a_n, self);
            let root = (p.r_eff * delta).sqrt();
            let (k_normal, k_shear) = (2.0 * p.y_eff * root, 8.0 * p.g_eff * root);
            // c_n = a_n sqrt(m* k_n) with the secant k_n = 2/3 of the tangent stiffness.
            let zeta_n = a_n / (2.0 * 1.5f64.sqrt());
            let zeta_s = law.damping.shear / (2.0 * mode_mass.sqrt());
            dt = dt.min(stable_step((k_normal / p.m_eff).sqrt(), zeta_n)).min(stable_step((k_shear / mode_mass).sqrt(), zeta_s));
        }
        dt
    }

    /// Rayleigh time of the balls [s], pi r sqrt(rho / G) / (0.1631 nu + 0.8766) with
    /// G = E / 2 (1 + nu): the time a Rayleigh wave takes across a ball, the step rule of EDEM
    /// (docs/validation.md compares it with [`MillConfig::critical_dt`]).
    pub fn rayleigh_time(&self) -> f64 {
        let g = self.ball_young / (2.0 * (1.0 + self.ball_poisson));
        std::f64::consts::PI * self.ball_radius * (self.ball_density / g).sqrt() / (0.1631 * self.ball_poisson + 0.8766)
    }

    /// The default time step for these settings [s]: 0.3 of [`MillConfig::critical_dt`] (the
    /// margin covers balls with several stuck, damped contacts at once), and at most
    /// [`ACCURATE_DT`], which keeps the energy residual under 0.5 % of the wall work where the
    /// dashpots are weak (docs/validation.md, 'The time step chosen on evidence').
    /// For Hertz–Mindlin the accuracy bound is [`HERTZ_STEPS_PER_CONTACT`] steps in the shortest
    /// contact, that of an impact at `hertz_impact_speed` (the study in docs/validation.md).
    pub fn recommended_dt(&self) -> f64 {
        (0.3 * self.critical_dt()).min(self.contact_law.accurate_dt(self))
    }

    /// The linear law's accuracy bound on the step: [`ACCURATE_DT`].
    pub(crate) fn linear_accurate_dt(&self) -> f64 {
        ACCURATE_DT
    }

    /// Hertz–Mindlin's accuracy bound on the step: [`HERTZ_STEPS_PER_CONTACT`] steps in the
    /// shortest contact, that of an impact at `hertz_impact_speed`.
    pub(crate) fn hertz_accurate_dt(&self) -> f64 {
        let pairs = HertzPair::of(self);
        let shortest = [pairs.ball_ball, pairs.ball_wall, pairs.ball_lid]
            .iter()
            .map(|p| p.contact_time(self.hertz_impact_speed))
            .fold(f64::INFINITY, f64::min);
        shortest / HERTZ_STEPS_PER_CONTACT
    }

    /// Refuse every setting outside its allowed range, naming the field.
    pub fn validate(&self) -> Result<()> {
        self.check_ranges()?;
        if self.n_balls == 0 || self.n_balls > MAX_BALLS {
            return Err(Error::config("n_balls", self.n_balls, &format!("1 to {MAX_BALLS} balls")));
        }
        if 2.0 * self.ball_radius >= 2.0 * self.bowl_radius || 2.0 * self.ball_radius >= self.bowl_height {
            return Err(Error::config(
                "ball_radius",
                self.ball_radius,
                &format!(
                    "a ball diameter smaller than the bowl diameter ({} m) and height ({} m)",
                    2.0 * self.bowl_radius,
                    self.bowl_height
                ),
            ));
        }
        // The placement grids the bowl's cross-section in cells of a ball diameter.
        if self.bowl_radius / self.ball_radius > MAX_BOWL_TO_BALL {
            return Err(Error::config(
                "ball_radius",
                self.ball_radius,
                &format!("at least bowl_radius / {MAX_BOWL_TO_BALL} = {:.3e} m", self.bowl_radius / MAX_BOWL_TO_BALL),
            ));
        }
        // Random loose packings do not exceed ~0.55 solid fraction; refuse more than that.
        let bowl_volume = std::f64::consts::PI * self.bowl_radius.powi(2) * self.bowl_height;
        let ball_volume = self.n_balls as f64 * 4.0 / 3.0 * std::f64::consts::PI * self.ball_radius.powi(3);
        if ball_volume > 0.55 * bowl_volume {
            return Err(Error::config(
                "n_balls",
                self.n_balls,
                &format!(
                    "balls filling at most 55 % of the bowl volume (here {:.0} %); use fewer or smaller balls",
                    100.0 * ball_volume / bowl_volume
                ),
            ));
        }
        // The run's laws can be built (Hertz–Mindlin: the dashpots of the requested
        // restitutions; an unreachable one is named).
        crate::contact::ContactLaws::of(self)?;
        let (dt, dt_max) = (self.dt(), self.critical_dt());
        if !(dt > 0.0 && dt <= dt_max) {
            return Err(Error::config(
                "dt",
                dt,
                &format!("dt <= {dt_max:.3e} s, the stability limit of the stiffest contact mode for these stiffness and damping settings"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_stiffness_of_equal_entities_is_half() {
        assert_eq!(series_stiffness(2.8e9, 2.8e9), 1.4e9);
    }

    #[test]
    fn default_is_valid_and_matches_table_1() {
        let c = MillConfig::default();
        c.validate().unwrap();
        // m = 2650 * 4/3 pi (0.01)^3 = 0.0111003 kg
        assert!((c.ball_mass() - 0.011_100_294).abs() < 1e-8);
        assert_eq!(c.ball_kn, 4.0 * c.ball_radius * 70e9);
    }

    #[test]
    fn the_hertz_step_puts_50_steps_in_the_shortest_contact() {
        // Agate on agate, r = 10 mm: Y* = 70e9 / (2 (1 - 0.17^2)) = 3.6041e10 Pa; ball-ball
        // m* = m/2, R* = r/2; at 10 m/s t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5) = 3.9153e-5 s (by
        // hand), shorter than ball-wall's (m* = m, R* = r: 4.4977e-5 s), and far above the
        // stability bound's 0.3 critical_dt, so dt = t_c / 50.
        let c = MillConfig { contact_law: ContactLawKind::HertzMindlin, ..MillConfig::default() };
        c.validate().unwrap();
        let (m, r) = (c.ball_mass(), c.ball_radius);
        let y = 70e9 / (2.0 * (1.0 - 0.17f64 * 0.17));
        let t_bb = 2.868 * ((0.5 * m) * (0.5 * m) / (0.5 * r * y * y * 10.0)).powf(0.2);
        assert!((t_bb - 3.9153e-5).abs() < 1e-8, "{t_bb}");
        assert!((c.recommended_dt() - t_bb / 50.0).abs() < 1e-15);
        assert!(0.3 * c.critical_dt() > c.recommended_dt());
        // Faster impacts overlap more, stiffen the contact and shorten it: a smaller step.
        let fast = MillConfig { hertz_impact_speed: 40.0, ..c.clone() };
        assert!(fast.recommended_dt() < c.recommended_dt() && fast.critical_dt() < c.critical_dt());
        // A step above the Hertz stability limit is refused, naming dt.
        let bad = MillConfig { dt: Some(1.1 * c.critical_dt()), ..c };
        assert!(matches!(bad.validate(), Err(Error::Config { field, .. }) if field == "dt"));
    }

    #[test]
    fn invalid_settings_name_the_field() {
        type Mutation = Box<dyn Fn(&mut MillConfig)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("ball_radius", Box::new(|c| c.ball_radius = -1.0)),
            ("ball_density", Box::new(|c| c.ball_density = 0.0)),
            ("ball_kn", Box::new(|c| c.ball_kn = f64::NAN)),
            ("viscous_normal", Box::new(|c| c.viscous_normal = -0.1)),
            ("local_damping", Box::new(|c| c.local_damping = 1.0)),
            ("ball_friction", Box::new(|c| c.ball_friction = -0.3)),
            ("settle_seconds", Box::new(|c| c.settle_seconds = -1.0)),
            ("dt", Box::new(|c| c.dt = Some(1e-4))),
            ("dt", Box::new(|c| c.dt = Some(f64::INFINITY))),
            ("dt", Box::new(|c| c.dt = Some(0.0))),
            ("n_balls", Box::new(|c| c.n_balls = 100)),
            ("ball_radius", Box::new(|c| c.ball_radius = 0.05)),
            ("ball_radius", Box::new(|c| c.ball_radius = 1e-12)),
            ("n_balls", Box::new(|c| c.n_balls = 20_000_000)),
            ("dt", Box::new(|c| c.viscous_normal = 9.6e307)),
            ("gravity", Box::new(|c| c.gravity = 1e9)),
            ("charge_damping", Box::new(|c| c.charge_damping = 1e300)),
            ("speed_ratio", Box::new(|c| c.speed_ratio = 1e30)),
        ];
        for (field, mutate) in cases {
            let mut c = MillConfig::default();
            mutate(&mut c);
            match c.validate() {
                Err(Error::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("expected a config error on {field}, got {other:?}"),
            }
        }
    }

    #[test]
    fn capped_settings_accept_their_cap_and_refuse_past_it() {
        type Set = fn(&mut MillConfig, f64);
        let caps: [(&str, Set, f64); 3] = [
            ("speed_ratio", |c, v| c.speed_ratio = v, MAX_SPEED_RATIO),
            ("gravity", |c, v| c.gravity = v, MAX_GRAVITY),
            ("charge_damping", |c, v| c.charge_damping = v, MAX_CHARGE_DAMPING),
        ];
        for (field, set, cap) in caps {
            let mut c = MillConfig::default();
            set(&mut c, cap);
            assert!(c.validate().is_ok(), "{field} = {cap} is allowed");
            set(&mut c, cap * (1.0 + 1e-12));
            match c.validate() {
                Err(e @ Error::Config { .. }) => assert!(e.to_string().contains(&format!("{field} = ")), "{e}"),
                other => panic!("expected a config error on {field}, got {other:?}"),
            }
        }
    }
}
