//! `locate` on whatever parses: a finite estimate whose result writes as
//! JSON, or a typed error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok((obs, ids)) = ctls_radar::json::parse_case(text) else { return };
    if let Ok(est) = ctls_radar::locate(&obs, &ctls_radar::LocateOptions::default()) {
        assert!(est.state.is_finite());
        let out = ctls_radar::json::result_json(&obs, &ids, &est, "fuzz");
        serde_json::to_string(&out).expect("the result writes");
    }
});
