//! The J1939 address claim's plan (docs/can.md), through
//! `check-config`: one claim per output source address with its own NAME
//! (`ecu_instance + k`), the NAME's fields checked against their widths,
//! and no claim when `[j1939] address_claim` is off. The claim's state
//! machine is unit-tested in src/can/j1939.rs; the real exchange with
//! cansend's crafted frames is the qemu harness's case 19-address-claim.

use std::path::Path;
use std::process::Output;

mod common;

fn check(dir: &Path, body: &str) -> Output {
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/epb-estimator.dbc");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, format!("[can]\ndbc = [\"{}\"]\n{body}", dbc.display())).unwrap();
    let mut cmd = common::binary();
    cmd.args(["check-config", "--config", cfg.to_str().unwrap()]);
    cmd.output().expect("run")
}

fn claims(out: &Output) -> Vec<String> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains("  claims  "))
        .map(str::to_string)
        .collect()
}

const CH: &str = "[[channels]]\nname = \"a\"\ninput_match = \"pgn\"\n";

#[test]
fn one_name_per_source_address() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Off: no claims.
    let out = check(d, CH);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(claims(&out).is_empty());
    // On, one channel: source address 0x80, NAME of the fields.
    let j = "[j1939]\naddress_claim = true\nidentity_number = 5\nmanufacturer_code = 3\nfunction = 9\nindustry_group = 1\n";
    let out = check(d, &format!("{j}{CH}"));
    let c = claims(&out);
    // identity 5, manufacturer 3 << 21, function 9 << 40, industry group 1 << 60.
    let name = 5u64 | 3 << 21 | 9 << 40 | 1 << 60;
    assert_eq!(c.len(), 1, "{c:?}");
    assert!(
        c[0].contains(&format!("source address 128 (0x80) with NAME 0x{name:016X}, silent 250 ms")),
        "{}",
        c[0]
    );
    // A second channel on its own source address: its own NAME, ECU instance + 1.
    let two =
        format!("{j}{CH}[[channels]]\nname = \"b\"\ninput_match = \"pgn\"\noutput_source_address = 0x81\n");
    let c = claims(&check(d, &two));
    assert_eq!(c.len(), 2, "{c:?}");
    assert!(
        c[1].contains(&format!("source address 129 (0x81) with NAME 0x{:016X}", name | 1 << 32)),
        "{}",
        c[1]
    );
    // A field too wide, and an ECU instance pushed past its 3 bits.
    let out = check(d, &format!("[j1939]\naddress_claim = true\nfunction_instance = 32\n{CH}"));
    assert_eq!(out.status.code(), Some(78));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("[j1939] function_instance = 32 does not fit its 5 bits")
    );
    let out = check(d, &two.replace("identity_number = 5", "identity_number = 5\necu_instance = 7"));
    assert_eq!(out.status.code(), Some(78));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("ecu_instance = 8"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = check(d, &format!("[j1939]\naddress_range_min = 200\naddress_range_max = 100\n{CH}"));
    assert_eq!(out.status.code(), Some(78));
}
