//! The in-process baseline of the Python package's `locate_arrays`: one
//! planar case read once, then solved `rounds` times on one thread by
//! `locate_in` with the default options, as the package does. The median
//! excludes reading the case, which `locate_arrays` does not do either.

use std::path::Path;
use std::time::Instant;

use ctls_radar::ctls_core::Workspace;
use ctls_radar::{LocateOptions, io as json, locate_in};

use crate::BoxResult;

/// `{"median_ms": …, "rounds": …, "targets": …}` for the case in `path`.
pub fn time_case(path: &Path, rounds: usize) -> BoxResult<String> {
    let text = std::fs::read_to_string(path)?;
    let obs = json::parse(&text)?.case;
    let options = LocateOptions::default();
    let mut times = Vec::with_capacity(rounds);
    for _ in 0..rounds.max(1) {
        let start = Instant::now();
        let est = locate_in(&obs, &options, &mut Workspace::new())?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(&est);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    Ok(
        serde_json::json!({"median_ms": median, "rounds": times.len(), "targets": obs.target_count()})
            .to_string(),
    )
}
