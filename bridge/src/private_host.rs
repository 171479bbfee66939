//! One machine playing several hosts: each "host" is a network namespace whose processes get a
//! private /dev/shm and /tmp in a mount namespace of their own, so nothing passes between hosts
//! through shared memory or temporary files by accident.
//!
//! Shared, without a crate dependency, by `caging-bridge bench` (this crate) and the three-host
//! test (tests/hosts.rs includes this file with `#[path]`): that test belongs to the launcher's
//! package, which must not link Zenoh. So this file uses std alone.

use std::path::{Path, PathBuf};

/// The `sh -c` script that makes a host of its own, then runs `"$0" "$@"`: private shared
/// memory and /tmp. The checkout and its target directory stay visible where they are (the
/// shared disk of real hosts), also when they lie under /tmp, as in a fresh clone in a
/// temporary folder: each one in `CG_KEEP_DIRS` (colon-separated) is bound aside in the new
/// /dev/shm before /tmp is covered, bound back at its own path on the new /tmp, and its aside
/// mount point removed so /dev/shm is left empty.
pub const PRIVATE_SHM_AND_TMP: &str = r#"set -e
mount -t tmpfs cg-shm /dev/shm
IFS=:
i=0
for d in $CG_KEEP_DIRS; do mkdir /dev/shm/.keep$i; mount --bind "$d" /dev/shm/.keep$i; i=$((i+1)); done
mount -t tmpfs cg-tmp /tmp
i=0
for d in $CG_KEEP_DIRS; do
  mkdir -p "$d"; mount --bind /dev/shm/.keep$i "$d"; umount /dev/shm/.keep$i; rmdir /dev/shm/.keep$i
  i=$((i+1))
done
unset IFS CG_KEEP_DIRS
exec "$0" "$@""#;

/// The environment variable [`PRIVATE_SHM_AND_TMP`] reads.
pub const KEEP_DIRS_VAR: &str = "CG_KEEP_DIRS";

/// The value of [`KEEP_DIRS_VAR`] for the directories a host's processes read or write: those
/// of `dirs` that the private /tmp would hide (the ones under /tmp), each once (a directory
/// inside another kept one comes with it).
pub fn kept_under_tmp(dirs: &[&Path]) -> String {
    let mut under: Vec<PathBuf> = dirs
        .iter()
        .map(|d| std::path::absolute(d).unwrap_or_else(|_| d.to_path_buf()))
        .filter(|d| d.starts_with("/tmp"))
        .collect();
    // Parents first, so their children are recognised as already kept.
    under.sort_by_key(|d| d.components().count());
    let mut kept: Vec<PathBuf> = Vec::new();
    for dir in under {
        if !kept.iter().any(|k| dir.starts_with(k)) {
            kept.push(dir);
        }
    }
    let kept: Vec<String> = kept.iter().map(|d| d.display().to_string()).collect();
    kept.join(":")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_folders_under_tmp_are_kept_and_a_folder_inside_a_kept_one_goes_with_it() {
        let kept = kept_under_tmp(&[
            Path::new("/tmp/ci/c/target"),
            Path::new("/work/main"),
            Path::new("/tmp/ci/c"),
            Path::new("/tmp/ci/c/target/debug"),
            Path::new("/tmp/other"),
        ]);
        // Shallowest first: the order they are bound aside in.
        assert_eq!(kept, "/tmp/other:/tmp/ci/c");
        assert_eq!(kept_under_tmp(&[Path::new("/work/wt/x")]), "");
    }
}
