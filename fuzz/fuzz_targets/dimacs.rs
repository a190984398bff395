//! `parse_dimacs` on arbitrary bytes (plain, or gzip when they start with its magic): the
//! result is a valid problem or a parse error, never a panic or another error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mrf_infer::{InferError, parse_dimacs};

fuzz_target!(|data: &[u8]| {
    match parse_dimacs(data, "fuzz") {
        Ok(p) => {
            p.check().expect("a parsed problem passes check()");
            // Small problems whose sums stay finite are also solved.
            if p.nodes <= 1 << 12
                && let Ok((mut g, direct)) = p.try_to_maxflow::<f64>()
            {
                let flow = g.maxflow() + direct;
                assert!(flow >= 0.0 && flow.is_finite(), "flow {flow}");
            }
        }
        Err(InferError::Parse(_)) => {}
        Err(e) => panic!("not a parse error: {e}"),
    }
});
