//! Fuzz harnesses over every parser of outside bytes, run by `bevheight bench fuzz`.
//!
//! A [`Target`] is one parser path as the node, replay or import runs it: the CDR decoders of
//! each input message (both the bag codec and RustDDS's, which ros2-client subscriptions use)
//! with the conversion that follows, the calibration file formats, the bag readers (MCAP
//! files, sqlite3 rows and files, `metadata.yaml`) and the weight loaders (`.bpk`,
//! `.safetensors`, `.ckpt`). [`run`] feeds it mutated seeds ([`mutate`]) and records, per
//! case: a panic (caught, its input saved), a hang (a watchdog ends the process after saving
//! the input), the bytes allocated at the case's peak against the target's stated bound
//! ([`crate::heap`]), and the typed error of each rejection.
//!
//! This is a stable-toolchain driver in the spirit of `cargo fuzz` (no coverage feedback, but
//! structure-aware seeds and havoc stacks), so it runs wherever the project builds.

pub mod mutate;
pub mod targets;

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand::rngs::StdRng;

pub use mutate::InputKind;
use mutate::Mutator;

/// What a case did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The input parsed (and passed the checks that follow).
    Accepted,
    /// The input was refused with this typed error (`family/Variant`).
    Rejected(String),
}

impl Outcome {
    /// A rejection named after `family` and the error's variant.
    pub fn rejected(family: &str, error: &dyn Debug) -> Self {
        Self::Rejected(format!("{family}/{}", variant(error)))
    }
}

/// The variant name of an error from its `Debug` text (`TooShort { .. }` → `TooShort`).
pub fn variant(error: &dyn Debug) -> String {
    let text = format!("{error:?}");
    let end = text
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(text.len());
    text[..end].to_owned()
}

/// A case's function: the input bytes to an outcome (a panic is a finding).
pub type CaseFn = Box<dyn FnMut(&[u8]) -> Outcome>;

/// One harness.
pub struct Target {
    /// Stable name (`cdr.image`, `bag.mcap`, …).
    pub name: &'static str,
    /// The path it exercises.
    pub about: &'static str,
    /// Valid inputs the cases are mutated from.
    pub seeds: Vec<Vec<u8>>,
    /// Binary or text mutations.
    pub kind: InputKind,
    /// Where edits concentrate on large seeds (see [`Mutator`]).
    pub focus: Option<usize>,
    /// The most bytes a case may allocate at its peak for an input of `n` bytes.
    pub alloc_bound: fn(usize) -> usize,
    /// [`Self::alloc_bound`] in words, for the report.
    pub alloc_bound_text: &'static str,
    /// Runs one case.
    pub run: CaseFn,
}

impl Debug for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Target")
            .field("name", &self.name)
            .field("seeds", &self.seeds.len())
            .finish_non_exhaustive()
    }
}

/// How long and how hard to fuzz one target.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Cases to run (after the seeds themselves).
    pub cases: u64,
    /// Stop earlier after this many seconds.
    pub max_seconds: f64,
    /// The run's seed: case `i` is mutated with an rng seeded from `(seed, i)`.
    pub seed: u64,
    /// A case running longer than this is a hang.
    pub hang_seconds: f64,
    /// Where the inputs of findings are written.
    pub findings: PathBuf,
    /// First case number (to replay one case: `first_case = i`, `cases = 1`).
    pub first_case: u64,
}

/// A distinct panic (by message location).
#[derive(Debug, Clone)]
pub struct PanicFinding {
    /// The panic message with its location.
    pub message: String,
    /// Cases that hit it.
    pub count: u64,
    /// The first such case's number and saved input.
    pub first_case: u64,
    /// Where that input was written.
    pub input: PathBuf,
}

/// What one target's run found.
#[derive(Debug, Clone)]
pub struct Report {
    /// The target.
    pub name: &'static str,
    /// Seeds, and how many were accepted unmutated (all, for a harness that reaches its
    /// deep path).
    pub seeds: usize,
    /// Seeds accepted.
    pub seeds_accepted: usize,
    /// Mutated cases run.
    pub cases: u64,
    /// Of those, accepted.
    pub accepted: u64,
    /// Rejections by typed error.
    pub rejections: BTreeMap<String, u64>,
    /// Panics by location.
    pub panics: Vec<PanicFinding>,
    /// Cases over the allocation bound, with the first one's input.
    pub over_alloc: Vec<(u64, usize, PathBuf)>,
    /// Largest peak allocation of a case (`None` without the metering allocator).
    pub max_alloc: Option<usize>,
    /// The bound in words.
    pub alloc_bound_text: &'static str,
    /// Slowest case.
    pub slowest: Duration,
    /// Wall time of the run.
    pub elapsed: Duration,
}

/// The running case as the watchdog saves it: target name, case number, input, findings
/// folder.
type CurrentCase = (String, u64, Arc<Vec<u8>>, PathBuf);

/// The case the watchdog looks at: start time (ms since the driver's epoch, 0 = none), its
/// name, number and input.
struct Watch {
    started_ms: AtomicU64,
    limit_ms: AtomicU64,
    current: Mutex<Option<CurrentCase>>,
    epoch: Instant,
}

fn watch() -> &'static Watch {
    static WATCH: OnceLock<Watch> = OnceLock::new();
    WATCH.get_or_init(|| {
        std::thread::Builder::new()
            .name("fuzz-watchdog".into())
            .spawn(watchdog)
            .expect("invariant: a thread can be spawned");
        Watch {
            started_ms: AtomicU64::new(0),
            limit_ms: AtomicU64::new(10_000),
            current: Mutex::new(None),
            epoch: Instant::now(),
        }
    })
}

/// Ends the process when a case overruns its limit, after saving its input.
fn watchdog() {
    loop {
        std::thread::sleep(Duration::from_millis(100));
        let w = watch();
        let started = w.started_ms.load(Ordering::Relaxed);
        if started == 0 {
            continue;
        }
        let now = w.epoch.elapsed().as_millis() as u64;
        if now.saturating_sub(started) > w.limit_ms.load(Ordering::Relaxed) {
            let current = w.current.lock().unwrap_or_else(|p| p.into_inner()).clone();
            if let Some((name, case, input, dir)) = current {
                let path = save(&dir, name.as_str(), "hang", case, &input);
                eprintln!(
                    "fuzz: HANG in {name}: case {case} ran over {} ms; input saved to {}",
                    w.limit_ms.load(Ordering::Relaxed),
                    path.display()
                );
            }
            std::process::exit(3);
        }
    }
}

/// Writes a finding's input; returns its path.
fn save(dir: &Path, target: &str, what: &str, case: u64, input: &[u8]) -> PathBuf {
    let _ = std::fs::create_dir_all(dir);
    let path = dir.join(format!("{target}-{what}-{case}.bin"));
    if let Err(e) = std::fs::write(&path, input) {
        eprintln!("fuzz: cannot save {}: {e}", path.display());
    }
    path
}

/// The message of the last panic on this thread (set by the driver's hook).
static LAST_PANIC: Mutex<Option<String>> = Mutex::new(None);

fn case_rng(seed: u64, case: u64) -> StdRng {
    StdRng::seed_from_u64(seed ^ case.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// The input of case `case` of a run with `seed` (what [`run`] fed the target).
pub fn case_input(target: &Target, seed: u64, case: u64) -> Vec<u8> {
    Mutator::new(&target.seeds, target.kind, target.focus).case(&mut case_rng(seed, case))
}

/// Fuzzes `target`: its seeds, then `opts.cases` mutated cases (or until `max_seconds`).
pub fn run(target: &mut Target, opts: &RunOptions) -> Report {
    let metered = crate::heap::installed();
    let w = watch();
    w.limit_ms
        .store((opts.hang_seconds * 1000.0) as u64, Ordering::Relaxed);
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let location = info
            .location()
            .map_or_else(String::new, |l| format!(" at {}:{}", l.file(), l.line()));
        let payload = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        *LAST_PANIC.lock().unwrap_or_else(|p| p.into_inner()) =
            Some(format!("{payload}{location}"));
    }));
    let mut report = Report {
        name: target.name,
        seeds: target.seeds.len(),
        seeds_accepted: 0,
        cases: 0,
        accepted: 0,
        rejections: BTreeMap::new(),
        panics: Vec::new(),
        over_alloc: Vec::new(),
        max_alloc: metered.then_some(0),
        alloc_bound_text: target.alloc_bound_text,
        slowest: Duration::ZERO,
        elapsed: Duration::ZERO,
    };
    let start = Instant::now();
    let seeds = target.seeds.clone();
    let mutator_seeds = target.seeds.clone();
    let mutator = Mutator::new(&mutator_seeds, target.kind, target.focus);
    if metered {
        crate::heap::start();
    }
    let total = seeds.len() as u64 + opts.cases;
    for i in 0..total {
        if i >= seeds.len() as u64 && start.elapsed().as_secs_f64() > opts.max_seconds {
            break;
        }
        let (case, input) = match seeds.get(i as usize) {
            Some(seed) => (u64::MAX - i, Arc::new(seed.clone())),
            None => {
                let case = opts.first_case + i - seeds.len() as u64;
                (case, Arc::new(mutator.case(&mut case_rng(opts.seed, case))))
            }
        };
        let is_seed = (i as usize) < seeds.len();
        *w.current.lock().unwrap_or_else(|p| p.into_inner()) = Some((
            target.name.to_owned(),
            case,
            input.clone(),
            opts.findings.clone(),
        ));
        let base = crate::heap::case_start();
        let t0 = Instant::now();
        w.started_ms
            .store(w.epoch.elapsed().as_millis() as u64 + 1, Ordering::Relaxed);
        let outcome = catch_unwind(AssertUnwindSafe(|| (target.run)(&input)));
        w.started_ms.store(0, Ordering::Relaxed);
        let took = t0.elapsed();
        let peak = crate::heap::case_peak(base);
        if is_seed {
            if matches!(outcome, Ok(Outcome::Accepted)) {
                report.seeds_accepted += 1;
            }
        } else {
            report.cases += 1;
            report.slowest = report.slowest.max(took);
        }
        if metered {
            report.max_alloc = report.max_alloc.map(|m| m.max(peak));
            if peak > (target.alloc_bound)(input.len()) {
                let path = if report.over_alloc.len() < 5 {
                    save(&opts.findings, target.name, "alloc", case, &input)
                } else {
                    PathBuf::new()
                };
                report.over_alloc.push((case, peak, path));
            }
        }
        match outcome {
            Ok(Outcome::Accepted) => report.accepted += u64::from(!is_seed),
            Ok(Outcome::Rejected(kind)) => {
                if !is_seed {
                    *report.rejections.entry(kind).or_default() += 1;
                }
            }
            Err(_) => {
                let message = LAST_PANIC
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .take()
                    .unwrap_or_else(|| "panic without a message".into());
                match report.panics.iter_mut().find(|p| p.message == message) {
                    Some(p) => p.count += 1,
                    None => {
                        let input_path = save(&opts.findings, target.name, "panic", case, &input);
                        report.panics.push(PanicFinding {
                            message,
                            count: 1,
                            first_case: case,
                            input: input_path,
                        });
                    }
                }
            }
        }
    }
    *w.current.lock().unwrap_or_else(|p| p.into_inner()) = None;
    crate::heap::stop();
    std::panic::set_hook(previous_hook);
    report.elapsed = start.elapsed();

    report
}

/// What one given input did: its outcome (or the panic message) and its peak allocation.
#[derive(Debug, Clone)]
pub struct InputResult {
    /// The outcome, or `Err` with the panic message.
    pub outcome: Result<Outcome, String>,
    /// Peak bytes allocated (`None` without the metering allocator).
    pub peak: Option<usize>,
    /// The target's bound for this input.
    pub bound: usize,
    /// Wall time.
    pub took: Duration,
}

/// Runs `target` once on each of `inputs` (a finding's saved input, a regression case).
pub fn run_inputs(target: &mut Target, inputs: &[Vec<u8>]) -> Vec<InputResult> {
    let metered = crate::heap::installed();
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        *LAST_PANIC.lock().unwrap_or_else(|p| p.into_inner()) = Some(info.to_string());
    }));
    if metered {
        crate::heap::start();
    }
    let out = inputs
        .iter()
        .map(|input| {
            let base = crate::heap::case_start();
            let t0 = Instant::now();
            let outcome = catch_unwind(AssertUnwindSafe(|| (target.run)(input))).map_err(|_| {
                LAST_PANIC
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .take()
                    .unwrap_or_default()
            });
            InputResult {
                outcome,
                peak: metered.then(|| crate::heap::case_peak(base)),
                bound: (target.alloc_bound)(input.len()),
                took: t0.elapsed(),
            }
        })
        .collect();
    crate::heap::stop();
    std::panic::set_hook(previous_hook);
    out
}

/// A scratch file that each case replaces, for loaders that only read it: only the bytes that
/// differ from the previous case are written. Weight packages are megabytes with edits near
/// their ends; rewriting (and truncating) the whole file was most of each case's time.
#[derive(Debug)]
pub struct CaseFile {
    path: PathBuf,
    file: std::fs::File,
    current: Vec<u8>,
}

impl CaseFile {
    /// Creates (or empties) the file at `path`.
    ///
    /// # Errors
    /// The file cannot be created.
    pub fn create(path: PathBuf) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)?;
        Ok(Self {
            path,
            file,
            current: Vec::new(),
        })
    }

    /// Where the case lies.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Makes the file hold exactly `bytes`.
    ///
    /// # Errors
    /// A write fails; the file's content is then unknown and the next call rewrites it whole.
    pub fn set(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        use std::os::unix::fs::FileExt;
        let old = &self.current;
        let prefix = old.iter().zip(bytes).take_while(|(a, b)| a == b).count();
        let result = if old.len() == bytes.len() {
            let suffix = old[prefix..]
                .iter()
                .rev()
                .zip(bytes[prefix..].iter().rev())
                .take_while(|(a, b)| a == b)
                .count();
            let end = bytes.len() - suffix;
            self.file
                .write_all_at(&bytes[prefix..end], prefix as u64)
                .map(|()| self.current[prefix..end].copy_from_slice(&bytes[prefix..end]))
        } else {
            self.file
                .write_all_at(&bytes[prefix..], prefix as u64)
                .and_then(|()| self.file.set_len(bytes.len() as u64))
                .map(|()| {
                    self.current.truncate(prefix);
                    self.current.extend_from_slice(&bytes[prefix..]);
                })
        };
        if result.is_err() {
            self.current.clear();
            self.file.set_len(0).ok();
        }
        result
    }
}

/// A scratch folder for targets that read files: in `/dev/shm` when it exists (tmpfs), else
/// the system temporary folder; removed when dropped.
pub fn scratch_dir() -> std::io::Result<tempfile::TempDir> {
    let shm = Path::new("/dev/shm");
    if shm.is_dir()
        && let Ok(dir) = tempfile::Builder::new()
            .prefix("bevheight-fuzz-")
            .tempdir_in(shm)
    {
        return Ok(dir);
    }
    tempfile::Builder::new().prefix("bevheight-fuzz-").tempdir()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_case_file_holds_exactly_each_case_it_is_given() {
        let seed: Vec<u8> = (0..20_000u32).map(|i| (i * 7 % 251) as u8).collect();
        let seeds = vec![seed.clone()];
        let mutator = Mutator::new(&seeds, InputKind::Binary, Some(512));
        let dir = scratch_dir().expect("scratch dir");
        let mut file = CaseFile::create(dir.path().join("case.bin")).expect("create");
        let mut rng = StdRng::seed_from_u64(3);
        let mut cases = vec![seed.clone(), Vec::new(), seed.clone(), seed];
        cases.extend((0..200).map(|_| mutator.case(&mut rng)));
        for (i, case) in cases.iter().enumerate() {
            file.set(case).expect("set");
            let on_disk = std::fs::read(file.path()).expect("read back");
            assert!(on_disk == *case, "case {i}: the file differs from the case");
        }
    }
}
