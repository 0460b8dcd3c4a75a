//! A batch input: every line parsed (and solved when it parses) on its own,
//! as `locate --batch` does; bad lines do not affect the others.
#![no_main]

use ctls_radar::io;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for line in data.split(|&b| b == b'\n') {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        let Ok(text) = std::str::from_utf8(line) else {
            continue;
        };
        if let Ok(parsed) = io::parse(text)
            && let Ok(est) = ctls_radar::locate(&parsed.case, &ctls_radar::LocateOptions::default())
        {
            assert!(est.state.check(&parsed.case).is_ok());
        }
    }
});
