//! The examples build (cargo test builds them) and run, and say what they promise.

use std::process::Command;

#[test]
fn custom_sink_runs_and_sw_lfse_filters_the_custom_adversary() {
    // target/<profile>/deps/<test> -> target/<profile>/examples/custom_sink
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|d| d.parent()).unwrap();
    let bin = dir.join("examples").join("custom_sink");
    assert!(bin.exists(), "{} was not built", bin.display());
    let o = Command::new(&bin).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let line = |rule: &str| {
        out.lines()
            .find(|l| l.starts_with(rule))
            .unwrap_or_else(|| panic!("no line for {rule}: {out}"))
            .to_string()
    };
    let late = |rule: &str| -> f64 {
        let l = line(rule);
        let v = l.split("largest over rounds 150..299: ").nth(1).unwrap();
        v.split(';').next().unwrap().parse().unwrap()
    };
    assert!(
        line("sw-lfse:").ends_with("converged at the end: true"),
        "{out}"
    );
    assert!(late("sw-lfse:") < 1e-6, "{out}");
    let t1 = line("sw-lfse: Theorem 1");
    let checked: u64 = t1
        .split(", ")
        .nth(1)
        .and_then(|c| c.split(' ').next())
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("{t1}"));
    assert!(checked > 100 && t1.ends_with(", 0 above it"), "{t1}");
    assert!(
        late("mean:") > 1e-2,
        "the lurker pulls the mean away: {out}"
    );
}
