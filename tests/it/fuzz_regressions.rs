//! What `bevheight bench fuzz` found, kept fixed: each saved input (tests/fixtures/fuzz/) is
//! read through the library and run through the harness (`--input`), which meters the
//! allocation; and a short deterministic run of every target stays clean.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use bevheight::bag::{BagError, BagReader, ReadFilter};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/fuzz")
        .join(name)
}

/// `bench fuzz` through the binary with the heap meter (`src/bin/bevheight-fuzz.rs`).
fn fuzz(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bevheight-fuzz"))
        .args(["bench", "fuzz", "--findings"])
        .arg(Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-findings"))
        .args(args)
        .output()
        .expect("run bevheight bench fuzz")
}

/// Runs one saved input through the harness; returns its report line.
fn harness_line(target: &str, file: &str) -> String {
    let out = fuzz(&[
        "--target",
        target,
        "--input",
        fixture(file).to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{target} on {file}: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// The peak allocation of a report line (`peak 0.3 MiB of …`), MiB.
fn peak_mib(line: &str) -> f64 {
    let after = line.split("peak ").nth(1).expect("a peak in the line");
    after
        .split(' ')
        .next()
        .and_then(|v| v.parse().ok())
        .expect("a number after `peak`")
}

/// Streams every message; returns how many came and the error that ended it, if any.
fn read_all(path: &Path) -> (usize, Option<BagError>) {
    let reader = match BagReader::open(path) {
        Ok(r) => r,
        Err(e) => return (0, Some(e)),
    };
    let mut n = 0;
    for m in reader.messages(&ReadFilter::default()).expect("stream") {
        match m {
            Ok(_) => n += 1,
            Err(e) => return (n, Some(e)),
        }
    }
    (n, None)
}

#[test]
fn a_record_length_past_the_end_of_an_mcap_file_is_refused_at_once() {
    let t0 = Instant::now();
    let (_, err) = read_all(&fixture("mcap_record_length_hang.mcap"));
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "took {:?}",
        t0.elapsed()
    );
    let err = err.expect("a typed error");
    assert!(matches!(err, BagError::Mcap { .. }), "{err:?}");
    let line = harness_line("bag.mcap", "mcap_record_length_hang.mcap");
    assert!(line.contains("rejected: bag/Mcap"), "{line}");
    assert!(peak_mib(&line) < 70.0, "{line}");
}

#[test]
fn a_corrupt_string_length_in_an_mcap_record_allocates_nothing() {
    let (_, err) = read_all(&fixture("mcap_string_length_4gib.mcap"));
    let err = err.expect("a typed error");
    assert!(matches!(err, BagError::Mcap { .. }), "{err:?}");
    let line = harness_line("bag.mcap", "mcap_string_length_4gib.mcap");
    assert!(line.contains("rejected: bag/Mcap"), "{line}");
    // It reserved 4097 MiB before the fix.
    assert!(peak_mib(&line) < 70.0, "{line}");
}

#[test]
fn a_record_longer_than_its_uncompressed_chunk_ends_the_chunk_instead_of_panicking() {
    // A file without a summary is scanned linearly; the broken chunk ends the scan like a
    // truncation, with a warning, and the messages before it are delivered.
    let path = fixture("mcap_chunk_record_overflow.mcap");
    let reader = BagReader::open(&path).expect("open");
    let mut messages = reader.messages(&ReadFilter::default()).expect("stream");
    let n = messages.by_ref().filter(Result::is_ok).count();
    let warnings = messages.warnings().join("; ");
    assert!(
        warnings.contains("Chunk ended in the middle of a record"),
        "{n} messages, warnings: {warnings}"
    );
    let line = harness_line("bag.mcap", "mcap_chunk_record_overflow.mcap");
    assert!(!line.contains("PANIC"), "{line}");
}

#[test]
fn a_short_run_of_every_fuzz_target_finds_nothing() {
    let out = fuzz(&["--cases", "300", "--max-seconds", "30"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("no findings"), "{stdout}");
    for (name, _) in bevheight::fuzz::targets::ALL {
        let row = stdout
            .lines()
            .find(|l| l.starts_with(&format!("| {name} |")))
            .unwrap_or_else(|| panic!("no row for {name}:\n{stdout}"));
        let cols: Vec<&str> = row.split('|').map(str::trim).collect();
        // | name | seeds ok | cases | …: every case ran, and the valid seeds passed.
        assert_eq!(cols[3], "300", "{row}");
        let (ok, all) = cols[2].split_once('/').expect("seeds ok as n/m");
        if !name.starts_with("weights.safetensors") && !name.starts_with("weights.ckpt") {
            assert_eq!(ok, all, "a seed of {name} is refused: {row}");
        }
    }
}

#[test]
fn a_safetensors_header_longer_than_its_file_is_refused_before_allocating() {
    let line = harness_line(
        "weights.safetensors",
        "safetensors_header_length.safetensors",
    );
    assert!(line.contains("rejected: weights/Weights"), "{line}");
    // 65.9 MiB before the fix; the model itself is far smaller.
    assert!(peak_mib(&line) < 32.0, "{line}");
}

#[test]
fn a_package_header_longer_than_its_file_is_refused_before_allocating() {
    let line = harness_line("weights.bpk", "bpk_metadata_length.bpk");
    assert!(line.contains("rejected: weights/BadPackage"), "{line}");
    // 80.0 MiB before the fix (burn allocates the declared metadata length first).
    assert!(peak_mib(&line) < 32.0, "{line}");
}
