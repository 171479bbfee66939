//! Log set-up shared by every binary: tracing to stderr, filtered by RUST_LOG.

/// Installs the tracing subscriber; `default_filter` applies when RUST_LOG is unset.
pub fn init(default_filter: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter)),
        )
        .with_writer(std::io::stderr)
        .init();
}
