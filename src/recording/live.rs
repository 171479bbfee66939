//! The live view: the recording's channels served over the Foxglove WebSocket protocol
//! (`caging run --live`) by the SDK's server, on the same context as the MCAP file.

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::Context as _;

/// The WebSocket server of a run, serving every channel of its context.
pub struct LiveServer {
    handle: foxglove::WebSocketServerHandle,
}

impl LiveServer {
    /// Serves `ctx`'s channels on `addr` (port 0: a free port, see [`LiveServer::port`]). The
    /// server runs on the SDK's own tokio runtime, off the launcher's loop; each client gets a
    /// bounded queue, so a slow viewer loses messages rather than slowing the run.
    pub fn start(
        ctx: &Arc<foxglove::Context>,
        addr: SocketAddr,
        scenario: &str,
    ) -> anyhow::Result<Self> {
        let handle = foxglove::WebSocketServer::new()
            .name(format!("caging {scenario}"))
            .context(ctx)
            .bind(addr.ip().to_string(), addr.port())
            .start_blocking()
            .with_context(|| format!("cannot serve the live view on {addr}"))?;
        Ok(Self { handle })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.handle.port()
    }

    /// Disconnects the clients and stops the server.
    pub fn stop(self) {
        self.handle.stop().wait_blocking();
    }
}
