//! The configuration parsers (TOML and the thesis's legacy recog.cfg): any text is a valid
//! configuration or an error naming what is wrong, never a panic; a TOML configuration that
//! parses writes back to TOML that parses to the same configuration.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vctx::Config;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = Config::from_toml(text, "fuzzed.toml") {
        let back = Config::from_toml(&c.to_toml(), "again.toml").expect("written TOML parses");
        assert_eq!(back, c);
    }
    let _ = Config::from_legacy(text, "fuzzed.cfg");
});
