//! The readers of `mfp grasp`'s stored files on arbitrary bytes: a grasp model file
//! (`rl_core::persist::from_bytes::<apprentice::GraspModel>`, the input of `mfp plan`) and a
//! stored test-view unit's payload (`mfp::grasp_experiment::decode_view_unit`, what `--resume`
//! and `mfp merge` read). Each gives a value or a typed error, never a panic or an allocation
//! of a declared size; a value read encodes back to bytes that read to the same encoding.
#![no_main]

use std::sync::OnceLock;

use apprentice::{AlMrf, GraspMethod, GraspModel};
use libfuzzer_sys::fuzz_target;
use mfp::grasp_experiment::decode_view_unit;
use rl_core::persist;

/// A valid model file's header (envelope of kind `apprentice::GraspModel`, version 1): the
/// input is also read behind it, so the payload decoder meets most inputs, not only those
/// that guess the header.
fn header() -> &'static [u8] {
    static HEADER: OnceLock<Vec<u8>> = OnceLock::new();
    HEADER.get_or_init(|| {
        let params = GraspMethod::Logistic
            .almrf_params()
            .expect("an AL-MRF method")
            .check()
            .expect("valid defaults");
        let dim = envs::grasp::R1_DIM;
        let n = dim + usize::from(params.lambda()) + usize::from(params.lambda() && params.future());
        let model = GraspModel::Classifier {
            method: GraspMethod::Logistic,
            model: AlMrf::from_weights(dim, &params, vec![0.0; n]).expect("a simple model"),
        };
        let file = persist::to_bytes(&model).expect("a model encodes");
        let payload = postcard::to_stdvec(&model).expect("a model encodes");
        file[..file.len() - payload.len()].to_vec()
    })
}

fuzz_target!(|data: &[u8]| {
    let mut framed = header().to_vec();
    framed.extend_from_slice(data);
    for bytes in [data, framed.as_slice()] {
        if let Ok(model) = persist::from_bytes::<GraspModel>(bytes) {
            let encoded = persist::to_bytes(&model).expect("a decoded model encodes");
            let again: GraspModel = persist::from_bytes(&encoded).expect("an encoded model reads");
            assert_eq!(persist::to_bytes(&again).expect("encodes"), encoded);
        }
    }
    if let Ok(unit) = decode_view_unit(data) {
        let encoded = postcard::to_stdvec(&unit).expect("a decoded unit encodes");
        let again = decode_view_unit(&encoded).expect("an encoded unit reads");
        assert_eq!(postcard::to_stdvec(&again).expect("encodes"), encoded);
    }
});
