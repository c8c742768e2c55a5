//! `pipeline::records::parse_records` (`certificates.jsonl`, read back by `eval`, `merge`
//! and `render`) on arbitrary bytes; records that parse are written and read back to the
//! same records.
#![no_main]

use std::path::Path;

use certipose::pipeline::records::{format_records, parse_records};
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let records = parse_records(Path::new(PATH), data);
    check(&records);
    if let Ok(records) = records {
        let back = parse_records(Path::new(PATH), format_records(&records).as_bytes())
            .expect("round trip");
        assert_eq!(back, records);
    }
});
