//! `bevheight bench fuzz`: runs the fuzz targets of [`crate::fuzz`] and prints a table.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::anyhow;

use crate::fuzz::{self, RunOptions, targets};

/// Arguments of `bevheight bench fuzz`.
#[derive(Debug, Clone, clap::Args)]
pub struct FuzzArgs {
    /// Targets to run (default: all; `--list` names them). A name ending in `.` or `*` selects
    /// a family, e.g. `cdr.`.
    #[arg(long = "target", value_delimiter = ',')]
    pub targets: Vec<String>,
    /// Lists the targets and exits.
    #[arg(long)]
    pub list: bool,
    /// Mutated cases per target.
    #[arg(long, default_value_t = 1_000_000)]
    pub cases: u64,
    /// At most this many seconds per target.
    #[arg(long, default_value_t = 600.0)]
    pub max_seconds: f64,
    /// The run's seed (case `i` is reproducible from seed and `i`).
    #[arg(long, default_value_t = 20_261_224)]
    pub seed: u64,
    /// A case running longer than this is a hang (the input is saved and the run ends).
    #[arg(long, default_value_t = 10.0)]
    pub hang_seconds: f64,
    /// Where inputs of findings are written.
    #[arg(long, default_value = "target/fuzz-findings")]
    pub findings: PathBuf,
    /// First case number (with `--cases 1`, replays one case of a run).
    #[arg(long, default_value_t = 0)]
    pub first_case: u64,
    /// Writes the input of case `--first-case` of each target to the findings folder and exits.
    #[arg(long)]
    pub save_input: bool,
    /// Runs the one selected target on these files instead (a finding's saved input): prints
    /// each outcome and peak allocation; exit status 1 on a panic or an allocation over the
    /// bound.
    #[arg(long)]
    pub input: Vec<PathBuf>,
}

fn selected(args: &FuzzArgs) -> anyhow::Result<Vec<&'static targets::TargetMaker>> {
    if args.targets.is_empty() {
        return Ok(targets::ALL.iter().collect());
    }
    let mut out = Vec::new();
    for want in &args.targets {
        let family = want.trim_end_matches('*');
        let found: Vec<_> = if family.ends_with('.') {
            targets::ALL
                .iter()
                .filter(|(n, _)| n.starts_with(family))
                .collect()
        } else {
            targets::find(want).into_iter().collect()
        };
        if found.is_empty() {
            let names: Vec<&str> = targets::ALL.iter().map(|(n, _)| *n).collect();
            return Err(anyhow!(
                "unknown fuzz target `{want}`; the targets are {}",
                names.join(", ")
            ));
        }
        out.extend(found);
    }
    Ok(out)
}

fn mib(bytes: usize) -> String {
    format!("{:.1} MiB", bytes as f64 / (1 << 20) as f64)
}

/// Runs the selected targets; exit status 1 when any found a panic, a hang or an allocation
/// over its bound.
pub fn run(args: &FuzzArgs) -> anyhow::Result<ExitCode> {
    let chosen = selected(args)?;
    if args.list {
        for (name, make) in chosen {
            let t = make()?;
            println!("{name:24} {} ({} seeds)", t.about, t.seeds.len());
        }
        return Ok(ExitCode::SUCCESS);
    }
    if args.save_input {
        std::fs::create_dir_all(&args.findings)?;
        for (name, make) in chosen {
            let t = make()?;
            let path = args
                .findings
                .join(format!("{name}-case-{}.bin", args.first_case));
            std::fs::write(&path, fuzz::case_input(&t, args.seed, args.first_case))?;
            println!("{}", path.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    if !args.input.is_empty() {
        return run_inputs(args, &chosen);
    }
    // Rejections log warnings by design (a truncated bag, a bad string): millions of them.
    super::set_log_level(tracing::Level::ERROR);
    if !crate::heap::installed() {
        eprintln!(
            "bench fuzz: this binary has no heap meter (allocations are not measured); run `bevheight-fuzz bench fuzz …` for them"
        );
    }
    let opts = RunOptions {
        cases: args.cases,
        max_seconds: args.max_seconds,
        seed: args.seed,
        hang_seconds: args.hang_seconds,
        findings: args.findings.clone(),
        first_case: args.first_case,
    };
    println!(
        "bench fuzz: seed {}, up to {} cases or {} s per target; a case over {} s is a hang",
        args.seed, args.cases, args.max_seconds, args.hang_seconds
    );
    println!(
        "\n| target | seeds ok | cases | accepted | rejected (typed errors) | panics | max alloc | bound | slowest case | cases/s |"
    );
    println!("|---|---:|---:|---:|---|---:|---:|---|---:|---:|");
    let mut findings = Vec::new();
    for (name, make) in chosen {
        let mut target = make()?;
        let r = fuzz::run(&mut target, &opts);
        let mut kinds: Vec<(&String, &u64)> = r.rejections.iter().collect();
        kinds.sort_by(|a, b| b.1.cmp(a.1));
        let shown: Vec<String> = kinds
            .iter()
            .take(4)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        let rejected: u64 = r.rejections.values().sum();
        println!(
            "| {name} | {}/{} | {} | {} | {rejected}: {}{} | {} | {} | {} | {:.1} ms | {:.0} |",
            r.seeds_accepted,
            r.seeds,
            r.cases,
            r.accepted,
            shown.join(", "),
            if kinds.len() > 4 {
                format!(", {} more kinds", kinds.len() - 4)
            } else {
                String::new()
            },
            r.panics.iter().map(|p| p.count).sum::<u64>(),
            r.max_alloc.map_or("n/a".into(), mib),
            r.alloc_bound_text,
            r.slowest.as_secs_f64() * 1e3,
            r.cases as f64 / r.elapsed.as_secs_f64().max(1e-9),
        );
        for p in &r.panics {
            findings.push(format!(
                "{name}: panic ×{} (first case {}, input {}): {}",
                p.count,
                p.first_case,
                p.input.display(),
                p.message
            ));
        }
        for (case, peak, path) in r.over_alloc.iter().take(3) {
            findings.push(format!(
                "{name}: case {case} allocated {} (over the bound; input {})",
                mib(*peak),
                path.display()
            ));
        }
        if r.over_alloc.len() > 3 {
            findings.push(format!(
                "{name}: {} cases over the allocation bound in all",
                r.over_alloc.len()
            ));
        }
    }
    if findings.is_empty() {
        println!("\nno findings: no panic, no hang, every allocation within its bound");
        Ok(ExitCode::SUCCESS)
    } else {
        println!("\nfindings:");
        for f in &findings {
            println!("- {f}");
        }
        Ok(ExitCode::from(1))
    }
}

fn run_inputs(args: &FuzzArgs, chosen: &[&targets::TargetMaker]) -> anyhow::Result<ExitCode> {
    let [(name, make)] = chosen else {
        return Err(anyhow!(
            "--input needs exactly one --target (got {})",
            chosen.len()
        ));
    };
    super::set_log_level(tracing::Level::ERROR);
    let mut target = make()?;
    let inputs = args
        .input
        .iter()
        .map(|p| std::fs::read(p).map_err(|e| anyhow!("reading fuzz input {}: {e}", p.display())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut ok = true;
    for (path, r) in args
        .input
        .iter()
        .zip(fuzz::run_inputs(&mut target, &inputs))
    {
        let over = r.peak.is_some_and(|p| p > r.bound);
        ok &= r.outcome.is_ok() && !over;
        println!(
            "{name} {}: {} | peak {} of {} | {:.1} ms",
            path.display(),
            match &r.outcome {
                Ok(fuzz::Outcome::Accepted) => "accepted".to_owned(),
                Ok(fuzz::Outcome::Rejected(kind)) => format!("rejected: {kind}"),
                Err(panic) => format!("PANIC: {panic}"),
            },
            r.peak.map_or("n/a".into(), mib),
            mib(r.bound),
            r.took.as_secs_f64() * 1e3,
        );
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
