//! `locate` on whatever parses: a finite estimate whose result writes as
//! JSON, or a typed error.
#![no_main]

use ctls_radar::io;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(parsed) = io::parse(text) else { return };
    if let Ok(est) = ctls_radar::locate(&parsed.case, &ctls_radar::LocateOptions::default()) {
        assert!(est.state.check(&parsed.case).is_ok());
        let result = io::result_json(&parsed.case, &parsed.ids, &est, &parsed.presentation, false);
        serde_json::to_string(&result).expect("the result writes");
    }
});
