//! Files written atomically: write to a temporary file beside the target, then rename.

use crate::error::{Result, SimError};
use std::path::Path;

/// Writes `bytes` to `path` atomically (a reader never sees a half-written file); the one
/// implementation lives in `nao_kick_optim::io`, this adds the simulator's error type.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nao_kick_optim::io::write_atomic(path, bytes).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_content_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }
}
