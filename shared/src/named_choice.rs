//! Settings chosen by name on the command line and in saved files. The shared crate has no
//! clap, so its enums of that kind parse through this one function.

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
