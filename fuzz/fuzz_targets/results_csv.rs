//! `bop::results::parse_results` (BOP results CSV) on arbitrary bytes, after the UTF-8 check
//! `read_results` makes; rows that parse are formatted and parsed back.
#![no_main]

use std::path::Path;

use certipose::bop::results::{format_results, parse_results};
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let rows = parse_results(Path::new(PATH), text);
    check(&rows);
    if let Ok(rows) = rows {
        let back = parse_results(Path::new(PATH), &format_results(&rows)).expect("round trip");
        assert_eq!(back.len(), rows.len());
    }
});
