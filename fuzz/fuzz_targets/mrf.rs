//! `parse_mrf` on arbitrary bytes: a model or a parse error, never a panic or another error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mrf_infer::{InferError, parse_mrf};

fuzz_target!(|data: &[u8]| {
    match parse_mrf(data, "fuzz") {
        Ok(m) => {
            assert!(m.has_uniform_labels());
            let zeros = vec![0; m.num_sites()];
            let e = m.energy(&zeros).expect("the all-zero labelling is valid");
            assert!(e.is_finite());
        }
        Err(InferError::Parse(_)) => {}
        Err(e) => panic!("not a parse error: {e}"),
    }
});
