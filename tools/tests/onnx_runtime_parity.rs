//! The shipped detector and orientation networks give the same outputs in tract (onboard) as in
//! onnxruntime: the fixture is onnxruntime's output on fixed inputs (tools/python/onnx_reference.py;
//! regenerate it whenever a shipped model is retrained).

use sang_perception::people::onnx::{OnnxNet, DETECTOR_FORMAT, ORIENTATION_FORMAT};
use sang_tools::detect::{SHIPPED_DETECTOR, SHIPPED_ORIENTATION};

/// The fixture's input rule, exactly: element i of case k.
fn fixed_input(n: usize, k: u64, low: f64, high: f64) -> Vec<f32> {
    (0..n as u64)
        .map(|i| {
            let h = (i.wrapping_mul(2_654_435_761).wrapping_add(k * 40_503)) % (1u64 << 32);
            (low + (high - low) * (h as f64 / 4_294_967_296.0)) as f32
        })
        .collect()
}

#[test]
fn tract_matches_onnxruntime_on_the_shipped_networks() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/onnx_reference.json"))
            .expect("fixture written by tools/python/onnx_reference.py");
    let fixture: serde_json::Value = serde_json::from_str(&text).unwrap();
    for (name, bytes, format) in [
        ("detector", SHIPPED_DETECTOR, DETECTOR_FORMAT),
        ("orientation", SHIPPED_ORIENTATION, ORIENTATION_FORMAT),
    ] {
        let m = &fixture["models"][name];
        let shape: Vec<usize> =
            m["shape"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
        let (low, high) = (m["low"].as_f64().unwrap(), m["high"].as_f64().unwrap());
        let outputs = m["outputs"].as_array().unwrap();
        let out_len = outputs[0].as_array().unwrap().len();
        let mut net =
            OnnxNet::from_bytes(bytes, format, [shape[0], shape[1], shape[2], shape[3]], out_len).unwrap();
        for (k, want) in outputs.iter().enumerate() {
            let x = fixed_input(shape.iter().product(), k as u64, low, high);
            let mut got = vec![0.0f32; out_len];
            net.run(&x, &mut got).unwrap();
            for (i, (g, w)) in got.iter().zip(want.as_array().unwrap()).enumerate() {
                let w = w.as_f64().unwrap() as f32;
                assert!(
                    (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
                    "{name} case {k} output {i}: tract {g}, onnxruntime {w}"
                );
            }
        }
    }
}
