//! The case parser on arbitrary bytes: a case of either kind or a typed
//! error.
#![no_main]

use ctls_radar::json::{self, ParsedCase};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok((case, ids)) = json::parse(text)
    {
        let targets = match &case {
            ParsedCase::Planar(obs) => obs.target_count(),
            ParsedCase::Detections(d) => d.target_count(),
        };
        assert_eq!(ids.len(), targets);
    }
});
