//! `parse_uai` on arbitrary bytes: a model or a parse error, never a panic or another error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mrf_infer::{InferError, UaiOptions, parse_uai};

fuzz_target!(|data: &[u8]| {
    // A lower label budget than the default keeps every execution small and fast; the bound
    // itself is what is being exercised.
    let options = UaiOptions {
        max_total_labels: 1 << 16,
        ..UaiOptions::default()
    };
    match parse_uai(data, "fuzz", &options) {
        Ok(m) => {
            let zeros = vec![0; m.mrf.num_sites()];
            let e = m
                .mrf
                .energy(&zeros)
                .expect("the all-zero labelling is valid");
            assert!(e.is_finite() && m.constant.is_finite());
        }
        Err(InferError::Parse(_)) => {}
        Err(e) => panic!("not a parse error: {e}"),
    }
});
