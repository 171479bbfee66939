//! Log set-up shared by every binary: tracing to stderr, filtered by `--log-level` or
//! RUST_LOG, in colour only when stderr is a terminal (a child's stderr is its log file).

use std::io::IsTerminal;

use tracing_subscriber::EnvFilter;

/// The filter to log at: RUST_LOG when set (and not empty), else `default_filter`.
pub fn filter_from_env(default_filter: &str) -> String {
    std::env::var("RUST_LOG")
        .ok()
        .filter(|f| !f.trim().is_empty())
        .unwrap_or_else(|| default_filter.to_string())
}

/// Checks a tracing filter (`warn`, `info,caging=debug`, ...); for command-line parsers.
pub fn parse_filter(filter: &str) -> Result<String, String> {
    EnvFilter::try_new(filter)
        .map(|_| filter.to_string())
        .map_err(|e| format!("{filter:?} is not a log filter (e.g. warn, info, caging=debug): {e}"))
}

/// Installs the tracing subscriber at `filter` (an invalid one falls back to `warn`).
pub fn init_with(filter: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_new(filter).unwrap_or_else(|_| EnvFilter::new("warn")))
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
}

/// Installs the tracing subscriber; `default_filter` applies when RUST_LOG is unset.
pub fn init(default_filter: &str) {
    init_with(&filter_from_env(default_filter));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_filters_are_checked_and_a_bad_one_is_named() {
        assert_eq!(
            parse_filter("info,caging=debug"),
            Ok("info,caging=debug".to_string())
        );
        let err = parse_filter("caging=loud").unwrap_err();
        assert!(err.contains("\"caging=loud\""), "{err}");
    }
}
