//! Who is alive in a run, cleaning up after those who are not, and removing a run entirely.
//!
//! These calls do file-system I/O: run them off any real-time loop (a helper thread or the
//! launcher).

use std::path::PathBuf;

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::{CallbackProgression, Node, ipc};

use crate::namespace::RunNamespace;

/// Where POSIX shared memory objects appear on Linux.
pub const SHM_DIR: &str = "/dev/shm";

#[derive(Debug, thiserror::Error)]
pub enum LivelinessError {
    #[error("cannot list the run's iceoryx2 nodes: {0:?}")]
    List(iceoryx2::node::NodeListFailure),
    #[error("cannot remove {path}: {source}")]
    Remove {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// One node of the run as a scan saw it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeEntry {
    pub name: String,
    pub pid: i32,
    pub alive: bool,
}

/// Lists the run's nodes, alive and dead.
pub fn list_nodes(namespace: &RunNamespace) -> Result<Vec<NodeEntry>, LivelinessError> {
    let mut entries = Vec::new();
    Node::<ipc::Service>::list(namespace.config(), |state| {
        let (view_details, alive) = match &state {
            NodeState::Alive(view) => (view.details().clone(), true),
            NodeState::Dead(view) => (view.details().clone(), false),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => (None, false),
        };
        if let Some(details) = view_details {
            entries.push(NodeEntry {
                name: details.name().to_string(),
                pid: details.process_id().value(),
                alive,
            });
        }
        CallbackProgression::Continue
    })
    .map_err(LivelinessError::List)?;
    Ok(entries)
}

/// Names of the run's dead nodes (their process died without cleaning up).
pub fn dead_nodes(namespace: &RunNamespace) -> Result<Vec<String>, LivelinessError> {
    Ok(list_nodes(namespace)?
        .into_iter()
        .filter(|n| !n.alive)
        .map(|n| n.name)
        .collect())
}

/// Removes the stale resources of every dead node of the run; returns the names cleaned.
pub fn clean_dead_nodes(namespace: &RunNamespace) -> Result<Vec<String>, LivelinessError> {
    let mut cleaned = Vec::new();
    Node::<ipc::Service>::list(namespace.config(), |state| {
        if let NodeState::Dead(view) = state {
            let name = view
                .details()
                .as_ref()
                .map(|d| d.name().to_string())
                .unwrap_or_default();
            if view.try_remove_stale_resources().is_ok() {
                cleaned.push(name);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(LivelinessError::List)?;
    Ok(cleaned)
}

/// Shared-memory files in `/dev/shm` that belong to the run.
pub fn shm_entries(namespace: &RunNamespace) -> Vec<PathBuf> {
    let prefix = namespace.prefix();
    let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect()
}

/// Removes everything the run created: dead nodes' resources through iceoryx2, then any
/// shared-memory file with the run's prefix and the run's root directory. Call it when every
/// process of the run has ended. Returns how many leftover files had to be removed by hand.
pub fn remove_run(namespace: &RunNamespace) -> Result<usize, LivelinessError> {
    // Best effort through iceoryx2 first; whatever it could not remove goes by prefix below.
    let _ = clean_dead_nodes(namespace);
    let mut removed = 0;
    for path in shm_entries(namespace) {
        match std::fs::remove_file(&path) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(LivelinessError::Remove { path, source }),
        }
    }
    let root = namespace.root_dir();
    match std::fs::remove_dir_all(&root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(source) => return Err(LivelinessError::Remove { path: root, source }),
    }
    Ok(removed)
}

/// Removes what earlier runs left when their launcher was killed: a run whose launcher PID
/// (encoded in its run id) is gone and which has no live node.
pub fn clean_stale_runs() {
    let Ok(dir) = std::fs::read_dir(crate::namespace::ROOT_BASE) else {
        return;
    };
    for entry in dir.filter_map(|e| e.ok()) {
        let run_id = entry.file_name().to_string_lossy().to_string();
        let Some(pid) = RunNamespace::launcher_pid(&run_id) else {
            continue;
        };
        if std::path::Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let Ok(namespace) = RunNamespace::new(&run_id) else {
            continue;
        };
        // A node list that cannot be read (a process killed while it was creating its node
        // leaves a half-written entry) counts as nobody alive: with the launcher gone, its
        // children were killed with it (PR_SET_PDEATHSIG).
        let any_alive = match list_nodes(&namespace) {
            Ok(nodes) => nodes.iter().any(|n| n.alive),
            Err(e) => {
                tracing::info!(
                    run_id,
                    "stale run's node list unreadable ({e}); removing it"
                );
                false
            }
        };
        if !any_alive {
            match remove_run(&namespace) {
                Ok(_) => tracing::info!(run_id, "removed a stale run left by a killed launcher"),
                Err(e) => tracing::warn!(run_id, "cannot remove stale run: {e}"),
            }
        }
    }
}
