//! `bop::detections::parse_detections` (COCO-style detections JSON, RLE masks with compressed
//! string or uncompressed list counts) on arbitrary bytes, after the UTF-8 check
//! `read_detections` makes. Every mask that parses is then decoded as a run would decode it:
//! against its own size when an image of that size could be read (a depth image is at most
//! `MAX_IMAGE_PIXELS`), and against a different size, which must be an error. A decoded mask
//! has exactly the pixels its odd runs count, and its counts survive the compressed string.
#![no_main]

use std::path::Path;

use certipose::bop::depth::MAX_IMAGE_PIXELS;
use certipose::bop::detections::parse_detections;
use certipose::bop::rle::{decode_counts, encode_counts};
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new(PATH);
    let set = parse_detections(path, text);
    check(&set);
    let Ok(set) = set else {
        return;
    };
    for detections in set.images.values() {
        for (i, d) in detections.iter().enumerate() {
            let (w, h) = (d.mask.width, d.mask.height);
            let wrong = d.region(path, i, w.wrapping_add(1), h);
            check(&wrong);
            assert!(wrong.is_err(), "a mask decoded against another size");
            if u64::from(w) * u64::from(h) <= MAX_IMAGE_PIXELS {
                let region = d.region(path, i, w, h);
                check(&region);
                let ones: u64 = d
                    .mask
                    .counts
                    .iter()
                    .skip(1)
                    .step_by(2)
                    .map(|&c| c as u64)
                    .sum();
                assert_eq!(u64::from(region.expect("checked at parse").count()), ones);
            }
            assert_eq!(
                decode_counts(&encode_counts(&d.mask.counts)).as_deref(),
                Ok(d.mask.counts.as_slice())
            );
        }
    }
});
