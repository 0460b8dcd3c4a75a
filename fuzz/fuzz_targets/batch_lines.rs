//! A batch input: every line parsed (and solved when it parses) on its own,
//! as `locate --batch` does; bad lines do not affect the others.
#![no_main]

use ctls_radar::json::{self, ParsedCase};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for line in data.split(|&b| b == b'\n') {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        let Ok(text) = std::str::from_utf8(line) else { continue };
        match json::parse(text) {
            Ok((ParsedCase::Planar(obs), _)) => {
                if let Ok(est) = ctls_radar::locate(&obs, &ctls_radar::LocateOptions::default()) {
                    assert!(est.state.is_finite());
                }
            }
            Ok((ParsedCase::Detections(d), _)) => {
                if let Ok(est) = ctls_radar::locate_detections(&d, &Default::default()) {
                    assert!(est.state.check(&d).is_ok());
                }
            }
            Err(_) => {}
        }
    }
});
