//! `locate` (or `locate_detections`) on whatever parses: a finite
//! estimate whose result writes as JSON, or a typed error.
#![no_main]

use ctls_radar::json::{self, ParsedCase};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok((case, ids)) = json::parse(text) else { return };
    let written = match case {
        ParsedCase::Planar(obs) => ctls_radar::locate(&obs, &ctls_radar::LocateOptions::default())
            .ok()
            .map(|est| {
                assert!(est.state.is_finite());
                serde_json::to_string(&json::result_json(&obs, &ids, &est, "fuzz"))
            }),
        ParsedCase::Detections(d) => ctls_radar::locate_detections(&d, &Default::default())
            .ok()
            .map(|est| {
                assert!(est.state.check(&d).is_ok());
                serde_json::to_string(&json::detections_result_json(&d, &ids, &est, "fuzz"))
            }),
    };
    if let Some(w) = written {
        w.expect("the result writes");
    }
});
