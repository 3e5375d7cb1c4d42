//! Command-line names of library enums: [`command_names!`] gives an enum
//! its `NAMES` (name and help, in declaration order), `name()`, `FromStr`
//! (a one-line usage error listing the known names) and `Display`, so the
//! library parses its own choices and `crate::cli` lists them as possible
//! values without a clap derive.

/// `command_names!(Type, "what it is", { Variant => "name", "help", ... })`.
macro_rules! command_names {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal, $help:literal),+ $(,)? }) => {
        impl $ty {
            /// The command-line names, each with its description, in
            /// declaration order (what `name` gives and `str::parse` takes).
            pub const NAMES: &'static [(&'static str, &'static str)] = &[$(($name, $help)),+];

            /// The command-line name.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = crate::error::Error;
            fn from_str(s: &str) -> crate::error::Result<Self> {
                match s {
                    $($name => Ok($ty::$variant),)+
                    other => Err(crate::error::Error::Usage(format!(
                        "unknown {} `{other}` (known: {})",
                        $what,
                        [$($name),+].join(", ")
                    ))),
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

pub(crate) use command_names;
