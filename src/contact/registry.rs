//! The registry of contact laws: `contact_laws!` generates, from the list of the laws a mill may
//! run (its invocation in `src/contact/mod.rs`, one entry a law), everything that names them.

/// The contact laws a mill may run, each one entry: its `ContactLawKind` variant (with its doc),
/// its `contact_law` name in config files, then either `in <module>` and four names in that
/// module, or four paths where they are: its law type (a composition of the parts, the step is
/// compiled once for each), the builder of its three laws from a validated config, its stability
/// limit ([`MillConfig::critical_dt`]) and its accuracy bound on the step (the default step is
/// the smaller of 0.3 of the limit and the bound, [`MillConfig::recommended_dt`]). An entry with
/// `in <module>` also declares its module (`pub mod <module>;`, the file
/// `src/contact/<module>.rs`: the invocation is in `src/contact/mod.rs` for that).
/// Everything that names the laws is generated from this list: [`ContactLawKind`] (its names,
/// parsing and the allowed values of config errors and docs/config.md), [`ContactLaws`],
/// [`ContactLaws::of`], the step rules and `with_laws!`, the one match that compiles a step per
/// law. A new law is a new file (its type, builder and step rules) and one entry in the list
/// (docs/model.md, "Adding a contact law").
///
/// [`MillConfig::critical_dt`]: crate::config::MillConfig::critical_dt
/// [`MillConfig::recommended_dt`]: crate::config::MillConfig::recommended_dt
/// [`ContactLawKind`]: crate::contact::ContactLawKind
/// [`ContactLaws`]: crate::contact::ContactLaws
/// [`ContactLaws::of`]: crate::contact::ContactLaws::of
macro_rules! contact_laws {
    // The entries one at a time into `[...]`, each as four paths. A law in a module of its own:
    // its module declared, its names in it.
    (@entry $d:tt [$( $done:tt )*] #[doc = $doc:literal] $variant:ident = $name:literal in $module:ident:
        $law:ident, $build:ident, $critical:ident, $accurate:ident; $( $rest:tt )*) => {
        pub mod $module;
        contact_laws!(@entry $d [$( $done )* #[doc = $doc] $variant = $name:
            $module::$law, $module::$build, $module::$critical, $module::$accurate;] $( $rest )*);
    };
    // A law whose four names are paths from the invocation.
    (@entry $d:tt [$( $done:tt )*] #[doc = $doc:literal] $variant:ident = $name:literal:
        $law:ty, $build:path, $critical:path, $accurate:path; $( $rest:tt )*) => {
        contact_laws!(@entry $d [$( $done )* #[doc = $doc] $variant = $name: $law, $build, $critical, $accurate;] $( $rest )*);
    };
    (@entry $d:tt [$( $done:tt )*]) => {
        contact_laws!(@laws $d; $( $done )*);
    };
    // What names the laws. The paths are from the crate: the invocation is in another module.
    (@laws $d:tt; $( #[doc = $doc:literal] $variant:ident = $name:literal: $law:ty, $build:path, $critical:path, $accurate:path; )+) => {
        /// Which contact law the mill runs (docs/model.md), by its `contact_law` name.
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum ContactLawKind {
            $( #[doc = $doc] $variant, )+
        }

        impl ContactLawKind {
            /// Every law, in registry order.
            pub const ALL: &'static [ContactLawKind] = &[$( ContactLawKind::$variant, )+];

            /// The allowed names, in words (config errors, docs/config.md).
            pub const EXPECTED: &'static str = quoted_names!($( $name ),+);

            /// Parse a law's name (`"linear"`, `"hertz_mindlin"`, ...).
            pub fn parse(name: &str) -> $crate::error::Result<Self> {
                match name {
                    $( $name => Ok(Self::$variant), )+
                    _ => Err($crate::error::Error::config("contact_law", name, concat!("one of ", listed_names!($( $name ),+)))),
                }
            }

            /// The name used in config files.
            pub fn name(self) -> &'static str {
                match self {
                    $( Self::$variant => $name, )+
                }
            }

            /// The law's stability limit on the step for `cfg` [s].
            pub(crate) fn critical_dt(self, cfg: &$crate::config::MillConfig) -> f64 {
                match self {
                    $( Self::$variant => $critical(cfg), )+
                }
            }

            /// The law's accuracy bound on the step for `cfg` [s].
            pub(crate) fn accurate_dt(self, cfg: &$crate::config::MillConfig) -> f64 {
                match self {
                    $( Self::$variant => $accurate(cfg), )+
                }
            }
        }

        /// The contact law a mill runs, picked once per run from `contact_law`: the step is
        /// compiled for each (a match, not a test per contact).
        #[derive(Clone, Copy, Debug)]
        pub enum ContactLaws {
            $( #[doc = $doc] $variant($crate::contact::material::PairLaws<$law>), )+
        }

        impl ContactLaws {
            /// Which law these are.
            pub fn kind(&self) -> ContactLawKind {
                match self {
                    $( Self::$variant(_) => ContactLawKind::$variant, )+
                }
            }

            /// The laws of a validated `cfg` (the error names the setting that cannot give a law).
            pub fn of(cfg: &$crate::config::MillConfig) -> $crate::error::Result<Self> {
                Ok(match cfg.contact_law {
                    $( ContactLawKind::$variant => Self::$variant($build(cfg)?), )+
                })
            }
        }

        contact_laws!(@match $d; $( $variant )+);
    };
    // `with_laws!` written out for the listed variants (`$d` is a `$`, for its own arguments).
    (@match $d:tt; $( $variant:ident )+) => {
        /// `$body` with `$name` bound to the run's laws, compiled once per law: the one match
        /// over the laws, generated from [`contact_laws!`]'s list.
        macro_rules! with_laws {
            ($d laws:expr, $d name:ident => $d body:expr) => {
                match $d laws {
                    $( $crate::contact::ContactLaws::$variant($d name) => $d body, )+
                }
            };
        }
    };
    // The list (the `$` first is for `with_laws!`'s own arguments: a macro cannot write one).
    ($d:tt; $( $entries:tt )+) => {
        contact_laws!(@entry $d [] $( $entries )+);
    };
}

/// The names `'a', 'b', 'c'` as one literal.
macro_rules! listed_names {
    ($first:literal $(, $rest:literal )*) => { concat!("'", $first, "'", $( ", '", $rest, "'", )*) };
}

/// The names `'a'`, `'a' or 'b'`, `'a', 'b' or 'c'`, ... as one literal.
macro_rules! quoted_names {
    ($only:literal) => { concat!("'", $only, "'") };
    ($a:literal, $b:literal) => { concat!("'", $a, "' or '", $b, "'") };
    ($first:literal, $( $rest:literal ),+) => { concat!("'", $first, "', ", quoted_names!($( $rest ),+)) };
}

#[cfg(test)]
mod tests {
    use crate::config::MillConfig;
    use crate::contact::{ContactLawKind, ContactLaws};

    #[test]
    fn the_registry_names_every_law_once_and_parses_its_names_back() {
        assert_eq!(quoted_names!("a"), "'a'");
        assert_eq!(quoted_names!("a", "b", "c"), "'a', 'b' or 'c'");
        assert_eq!(listed_names!("a", "b", "c"), "'a', 'b', 'c'");
        // The allowed values as config errors and docs/config.md give them: every law's name
        // once, in registry order.
        let names: Vec<&str> = ContactLawKind::ALL.iter().map(|k| k.name()).collect();
        let (last, rest) = names.split_last().expect("at least one law");
        let quoted = |n: &[&str]| n.iter().map(|n| format!("'{n}'")).collect::<Vec<_>>().join(", ");
        let expected = if rest.is_empty() { quoted(&[last]) } else { format!("{} or '{last}'", quoted(rest)) };
        assert_eq!(ContactLawKind::EXPECTED, expected);
        assert!(names.contains(&"linear") && names.contains(&"hertz_mindlin"), "{names:?}");
        for &kind in ContactLawKind::ALL {
            assert_eq!(ContactLawKind::parse(kind.name()).expect("a listed name"), kind);
            assert_eq!(names.iter().filter(|&&n| n == kind.name()).count(), 1, "{} twice", kind.name());
            // The laws built for a kind are of its variant, and the step rules are finite steps.
            let cfg = MillConfig { contact_law: kind, ..MillConfig::default() };
            assert_eq!(ContactLaws::of(&cfg).expect("the default materials give laws").kind(), kind);
            let (critical, accurate) = (kind.critical_dt(&cfg), kind.accurate_dt(&cfg));
            assert!(critical > 0.0 && critical.is_finite() && accurate > 0.0, "{}: {critical} s, {accurate} s", kind.name());
            assert_eq!(cfg.recommended_dt(), (0.3 * critical).min(accurate));
        }
        let listed = names.iter().map(|n| format!("'{n}'")).collect::<Vec<_>>().join(", ");
        let err = ContactLawKind::parse("no_such_law").expect_err("not a law").to_string();
        assert_eq!(err, format!("invalid config: contact_law = no_such_law: one of {listed}"));
    }
}
