//! Headerless raw files: the dimensions, sample type and byte order are given.

use std::path::Path;

use super::source::{samples_at, MAP_FROM};
use super::RawSpec;
use crate::error::{Error, Result};
use crate::volume::{voxel_count, Volume};

/// Loads a headerless raw file; its size must be exactly `header_bytes` plus the samples.
pub fn load_raw(path: &Path, spec: &RawSpec) -> Result<Volume> {
    load_raw_within(path, spec, None, None)
}

/// [`load_raw`], refusing samples of more than `limit` bytes before any is read. A file of
/// at least `map_from` bytes (default [`MAP_FROM`]) is mapped and its samples read in place
/// when stored as this machine stores them; a smaller one is read straight into the samples.
pub(super) fn load_raw_within(
    path: &Path,
    spec: &RawSpec,
    limit: Option<u64>,
    map_from: Option<u64>,
) -> Result<Volume> {
    let n = voxel_count(spec.dims)?;
    let need = (n as u128) * spec.sample_type.size() as u128 + spec.header_bytes as u128;
    let have = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len() as u128;
    if have != need {
        let (word, diff) = if have < need {
            ("short", need - have)
        } else {
            ("long", have - need)
        };
        return Err(Error::format(
            path,
            format!(
                "raw file is {have} bytes but {}x{}x{} {} samples after {} header bytes need {need}: {diff} bytes too {word}",
                spec.dims[0], spec.dims[1], spec.dims[2], spec.sample_type.name(), spec.header_bytes
            ),
        ));
    }
    super::within(n * spec.sample_type.size(), limit, path)?;
    let samples = samples_at(
        path,
        (have as u64, spec.header_bytes),
        (n, spec.sample_type, spec.endian),
        map_from.unwrap_or(MAP_FROM),
    )
    .map_err(|e| Error::io(path, e))?;
    Volume::new(spec.dims, [1.0; 3], samples)
}
