//! Reading the renderer's own cache files (the pipeline cache, the study's ground truth): a
//! cache is an optimisation, so a file that cannot be read as one is a miss, not an error.

use std::io::Read;
use std::path::Path;

/// The bytes of a cache file of at most `limit` bytes: `Ok(None)` when it does not exist,
/// `Err(why)` when it is not a regular file (a FIFO would block the read, a device such as
/// `/dev/zero` grow it without bound), is larger than `limit`, or cannot be read. The limit is
/// counted on the bytes read, so nothing beyond it is held even if the file grows meanwhile.
pub(crate) fn read_cache_file(path: &Path, limit: u64) -> Result<Option<Vec<u8>>, String> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e.to_string()),
        Ok(m) if !m.is_file() => return Err("not a regular file".into()),
        Ok(_) => {}
    }
    let mut data = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(limit.saturating_add(1)).read_to_end(&mut data))
        .map_err(|e| e.to_string())?;
    if data.len() as u64 > limit {
        return Err(format!("larger than {limit} bytes"));
    }
    Ok(Some(data))
}
