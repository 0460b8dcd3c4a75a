//! The case parser on arbitrary bytes: a case with one id per target, or
//! a typed error.
#![no_main]

use ctls_radar::io;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(parsed) = io::parse(text)
    {
        assert_eq!(parsed.ids.len(), parsed.case.target_count());
    }
});
