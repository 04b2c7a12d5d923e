//! Settings chosen by name on the command line and in saved files. The shared crate has no
//! clap, so its enums of that kind get their names and their parse from one macro.

/// The choice among `all` whose `name` is `text`; otherwise an error that names `what` and
/// every choice.
pub(crate) fn parse<T: Copy>(
    all: &[T],
    name: fn(T) -> &'static str,
    text: &str,
    what: &str,
) -> Result<T, String> {
    all.iter().copied().find(|&c| name(c) == text).ok_or_else(|| {
        let names: Vec<_> = all.iter().map(|&c| name(c)).collect();
        format!("unknown {what} {text:?}; the choices are {}", names.join(", "))
    })
}

/// `ALL`, `name` and `FromStr` for a fieldless enum from one table of its variants' names
/// (the names serde's kebab-case gives them, so the command line and saved files agree);
/// `what` names the setting in a parse error.
macro_rules! named_choice {
    ($choice:ty, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $choice {
            pub const ALL: [Self; [$(stringify!($variant)),+].len()] = [$(Self::$variant),+];

            /// The name on the command line and in saved settings (serde's kebab-case).
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name),+
                }
            }
        }

        impl std::str::FromStr for $choice {
            type Err = String;

            fn from_str(s: &str) -> Result<Self, Self::Err> {
                crate::named_choice::parse(&Self::ALL, Self::name, s, $what)
            }
        }
    };
}

pub(crate) use named_choice;
