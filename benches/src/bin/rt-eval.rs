//! `rt-eval` (scripts/eval): N randomized lockstep trials of a task pipeline, the paper's table.
use clap::Parser;
use std::path::PathBuf;

/// `scripts/eval [PIPELINE] --trials N --seed S [--set KEY=VALUE]... [--record-demos DIR] [--videos DIR [--videos-all]]`
#[derive(Parser)]
#[command(name = "scripts/eval", about = "Evaluate a task pipeline over N randomized lockstep trials")]
struct Cli {
    /// Pipeline name in config/pipelines/ or a path to a .toml.
    #[arg(default_value = "task-g1")]
    pipeline: String,
    #[arg(long, default_value_t = 10)]
    trials: u32,
    /// Trial i uses seed S + i (scene randomization and the noisy oracle).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Passed to every trial's scripts/start.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Keep successful trials as MCAP with every camera frame (demonstrations for scripts/hit/),
    /// rendered at --demo-size, with DART noise on the executed command and arm targets.
    #[arg(long)]
    record_demos: Option<PathBuf>,
    /// Camera size of recorded demonstrations, WIDTHxHEIGHT (the committed learned skills' size).
    #[arg(long, default_value = "128x96", value_parser = parse_wh)]
    demo_size: (u32, u32),
    /// Record demonstrations without the DART noise.
    #[arg(long)]
    no_dart: bool,
    /// Keep a chase-camera video (scripts/start --video) of every failed trial in DIR, named
    /// seedS-KIND.mp4 (S the seed, KIND the failure kind); the table (OUT/latest.md) links them.
    #[arg(long, value_name = "DIR")]
    videos: Option<PathBuf>,
    /// With --videos: keep the video of every trial (successes as seedS-success.mp4).
    #[arg(long, requires = "videos")]
    videos_all: bool,
    /// Output folder.
    #[arg(long, default_value = "eval-results")]
    out: PathBuf,
    /// Run no trial: write the paper's table (OUT/latest.md) from finished evaluations, LABEL:TRIAL=DIR
    /// (TRIAL: pick-place | task; DIR: an earlier `--out`), e.g. `learned:task=eval-results/learned-heldout-task`.
    #[arg(long = "table", value_name = "LABEL:TRIAL=DIR", value_parser = rt_bench::eval_table::TableRun::parse)]
    table: Vec<rt_bench::eval_table::TableRun>,
}

fn parse_wh(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("'{s}': expected WIDTHxHEIGHT, e.g. 128x96"))?;
    let p = |v: &str| {
        v.trim().parse::<u32>().ok().filter(|n| (16..=4096).contains(n)).ok_or_else(|| format!("'{s}': sides must be 16…4096 px"))
    };
    Ok((p(w)?, p(h)?))
}

fn main() {
    let c = Cli::parse();
    let root = std::env::var_os("G1RT_ROOT").map(PathBuf::from).unwrap_or_else(|| std::env::current_dir().expect("cwd"));
    let bin_dir =
        std::env::current_exe().ok().and_then(|p| p.parent().map(|p| p.to_path_buf())).unwrap_or_else(|| root.join("target/release"));
    let out = if c.out.is_absolute() { c.out.clone() } else { root.join(&c.out) };
    if !c.table.is_empty() {
        match rt_bench::eval_table::write_table(&root, &out, &c.table) {
            Ok(md) => print!("{md}"),
            Err(e) => {
                eprintln!("error: {e:#}");
                std::process::exit(1);
            }
        }
        return;
    }
    let videos = c.videos.map(|d| rt_bench::eval::Videos { dir: if d.is_absolute() { d } else { root.join(d) }, all: c.videos_all });
    let args = rt_bench::eval::EvalArgs {
        root,
        bin_dir,
        pipeline: c.pipeline,
        trials: c.trials,
        seed: c.seed,
        sets: c.sets,
        record_demos: c.record_demos.map(|dir| rt_bench::eval::Demos { dir, size_wh: c.demo_size, dart: !c.no_dart }),
        videos,
        out,
    };
    match rt_bench::eval::run(&args) {
        Ok(r) => {
            let mut brief = r.clone();
            if let Some(o) = brief.as_object_mut() {
                o.remove("per_trial");
                o.remove("sets");
            }
            println!("{brief}");
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}
