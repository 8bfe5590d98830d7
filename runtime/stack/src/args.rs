//! The robot binaries' command lines, parsed by hand: `clap` is off-board weight (the onboard
//! dependency check refuses it in this crate's tree), and `sang-robot` and `sang-node` take a dozen
//! `--flag [VALUE]` options each. `sang` (in `sang-tools`) keeps clap for its own commands and
//! hands `sang node` through to [`crate::node::NodeArgs::parse`] unchanged.

/// A wrong command line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Usage {
    /// `--help` or `-h`.
    #[error("help requested")]
    Help,
    /// A required argument is missing.
    #[error("missing {0}")]
    Missing(&'static str),
    /// An argument nobody takes.
    #[error("unexpected argument {0:?}")]
    Unexpected(String),
    /// A flag without its value.
    #[error("{0} needs a value")]
    NoValue(String),
    /// A robot configuration that does not load (every wrong key named).
    #[error("{0}")]
    Config(String),
    /// A value that does not parse.
    #[error("{flag} {value:?}: {why}")]
    Bad {
        /// The flag.
        flag: String,
        /// Its value.
        value: String,
        /// Why it does not parse.
        why: String,
    },
}

/// Arguments still to parse: `--flag VALUE` or `--flag=VALUE`.
#[derive(Debug)]
pub struct ArgList {
    args: std::collections::VecDeque<String>,
    /// The value of the last `--flag=VALUE`, until [`ArgList::value`] takes it.
    inline: Option<String>,
}

impl ArgList {
    /// The arguments after the program name.
    pub fn new(args: impl IntoIterator<Item = String>) -> Self {
        Self { args: args.into_iter().collect(), inline: None }
    }

    /// The next flag or positional argument (`--help` is [`Usage::Help`]).
    pub fn next_arg(&mut self) -> Result<Option<String>, Usage> {
        if let Some(v) = self.inline.take() {
            return Err(Usage::Unexpected(v));
        }
        let Some(a) = self.args.pop_front() else { return Ok(None) };
        if a == "--help" || a == "-h" {
            return Err(Usage::Help);
        }
        match a.split_once('=') {
            Some((flag, value)) if flag.starts_with("--") => {
                self.inline = Some(value.to_owned());
                Ok(Some(flag.to_owned()))
            }
            _ => Ok(Some(a)),
        }
    }

    /// The value of `flag`.
    pub fn value(&mut self, flag: &str) -> Result<String, Usage> {
        self.inline.take().or_else(|| self.args.pop_front()).ok_or_else(|| Usage::NoValue(flag.to_owned()))
    }

    /// The value of `flag`, parsed by `parse`.
    pub fn parsed<T, E: std::fmt::Display>(
        &mut self,
        flag: &str,
        parse: impl FnOnce(&str) -> Result<T, E>,
    ) -> Result<T, Usage> {
        let value = self.value(flag)?;
        parse(&value).map_err(|why| Usage::Bad { flag: flag.to_owned(), value, why: why.to_string() })
    }
}

/// Runs `main` on a parsed command line: `--help` prints `usage` (exit 0), a wrong command line
/// prints the error and `usage` (exit 2), an error of `main` prints its chain (exit 1).
pub fn exit_code<A>(
    parsed: Result<A, Usage>,
    usage: &str,
    main: impl FnOnce(A) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    match parsed {
        Ok(a) => match main(a) {
            Ok(()) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("Error: {e:?}");
                std::process::ExitCode::FAILURE
            }
        },
        Err(Usage::Help) => {
            println!("{usage}");
            std::process::ExitCode::SUCCESS
        }
        Err(Usage::Config(e)) => {
            // The file's errors say what is wrong, each with its key: the usage would hide them.
            eprintln!("error: {e}");
            std::process::ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e}\n{usage}");
            std::process::ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(a: &[&str]) -> ArgList {
        ArgList::new(a.iter().map(|s| s.to_string()))
    }

    #[test]
    fn flags_take_their_value_after_a_space_or_an_equals_sign() {
        let mut l = list(&["--seed", "3", "--groups=ahc", "policy"]);
        assert_eq!(l.next_arg().unwrap().as_deref(), Some("--seed"));
        assert_eq!(l.value("--seed").unwrap(), "3");
        assert_eq!(l.next_arg().unwrap().as_deref(), Some("--groups"));
        assert_eq!(l.value("--groups").unwrap(), "ahc");
        assert_eq!(l.next_arg().unwrap().as_deref(), Some("policy"));
        assert_eq!(l.next_arg().unwrap(), None);
    }

    #[test]
    fn a_wrong_command_line_says_what_is_wrong() {
        assert_eq!(list(&["--help"]).next_arg(), Err(Usage::Help));
        assert_eq!(list(&[]).value("--seed"), Err(Usage::NoValue("--seed".into())));
        let mut l = list(&["--realtime=yes"]);
        assert_eq!(l.next_arg().unwrap().as_deref(), Some("--realtime"));
        assert_eq!(l.next_arg(), Err(Usage::Unexpected("yes".into())));
        let bad = list(&["x"]).parsed("--seed", str::parse::<u64>);
        assert!(
            matches!(bad, Err(Usage::Bad { ref flag, ref value, .. }) if flag == "--seed" && value == "x")
        );
    }
}
