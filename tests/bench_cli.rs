//! `caging bench --quick` writes bench.json with every transport. Timings are not asserted:
//! CI machines are shared and noisy; this only checks the command runs end to end, reaps its
//! peers and reports every transport.

use std::process::Command;

#[test]
fn quick_bench_writes_every_transport() {
    let out = std::env::temp_dir().join(format!("caging-bench-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(env!("CARGO_BIN_EXE_caging"))
        .args([
            "bench",
            "--quick",
            "--samples",
            "20",
            "--sections",
            "transport,step",
        ])
        .arg("--out")
        .arg(&out)
        .status()
        .expect("caging bench starts");
    assert!(status.success(), "caging bench failed: {status}");
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json written");
    let report: serde_json::Value = serde_json::from_str(&text).expect("bench.json parses");
    let transports = report["transport"].as_array().expect("transport array");
    for name in [
        "ours",
        "ours-whole",
        "ours-copy",
        "iceoryx2",
        "iceoryx2-read",
        "uds",
        "udp",
        "crossbeam",
    ] {
        for mode in ["poll", "wait"] {
            assert!(
                transports.iter().any(|t| t["transport"] == name
                    && t["mode"] == mode
                    && t["skipped"].is_null()
                    && t["samples"].as_u64().unwrap_or(0) > 0),
                "{name} {mode} missing from bench.json"
            );
        }
    }
    assert!(
        !report["control_step"]
            .as_array()
            .expect("control_step")
            .is_empty()
    );
    assert!(out.join("latency_p50.svg").exists());
    let _ = std::fs::remove_dir_all(&out);
}
