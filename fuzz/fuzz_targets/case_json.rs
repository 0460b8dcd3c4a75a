//! The case parser on arbitrary bytes: a case or a typed error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok((obs, ids)) = ctls_radar::json::parse_case(text)
    {
        assert_eq!(ids.len(), obs.target_count());
    }
});
