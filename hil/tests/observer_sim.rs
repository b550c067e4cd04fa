//! Section 3.4 in the simulator: with only the angles measured, the observer-fed supervisor
//! still detects case 2 after its onset, and raises no alarm without a fault.

mod common;

use common::{config, hil, ok, read, TempDir};
use serde_json::Value;

fn summary(dir: &std::path::Path) -> Value {
    serde_json::from_str(&read(&dir.join("summary.json"))).unwrap()
}

#[test]
fn observer_variant_detects_after_the_onset_and_never_without_a_fault() {
    let dir = TempDir::new("observer");
    let sc = config("scenarios/observer-case2.toml");
    let out = dir.join("fault");
    ok(&hil([
        "sim",
        sc.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let s = summary(&out);
    let t = s["detection_time_s"]
        .as_f64()
        .expect("case 2 is detected from the estimate");
    let onset = s["fault"]["onset_s"].as_f64().unwrap();
    assert!(t >= onset, "detected at {t} s, before the onset {onset} s");

    // The same configuration without the fault.
    let text = read(&sc)
        .replace(
            "plant = \"../plant.toml\"",
            &format!("plant = {:?}", config("plant.toml").to_str().unwrap()),
        )
        .replace(
            "bank = \"../bank.toml\"",
            &format!("bank = {:?}", config("bank.toml").to_str().unwrap()),
        );
    let start = text.find("[fault]").unwrap();
    let end = start + text[start..].find("\n\n").unwrap();
    let mut free = text.clone();
    free.replace_range(start..end, "");
    let p = dir.join("free.toml");
    std::fs::write(&p, free).unwrap();
    let out = dir.join("free");
    ok(&hil([
        "sim",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let s = summary(&out);
    assert!(s["detection_time_s"].is_null(), "false alarm: {s}");
    assert_eq!(s["detections"], 0);
}

#[test]
fn observer_variant_is_refused_with_a_sliding_reference() {
    let dir = TempDir::new("observer-bad");
    let text = read(&config("scenarios/observer-case2.toml"))
        .replace(
            "plant = \"../plant.toml\"",
            &format!("plant = {:?}", config("plant.toml").to_str().unwrap()),
        )
        .replace(
            "bank = \"../bank.toml\"",
            &format!("bank = {:?}", config("bank.toml").to_str().unwrap()),
        )
        .replace(
            "reference = \"activation\"",
            "reference = \"sliding\"\nwindow_s = 0.25",
        );
    let p = dir.join("s.toml");
    std::fs::write(&p, text).unwrap();
    let err = common::bad_input(&hil([
        "sim",
        p.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
    ]));
    assert!(err.contains("key `detector.reference`"), "{err}");
}
