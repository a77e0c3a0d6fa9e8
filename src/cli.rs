//! Command-line arguments and exit codes. The commands themselves are in `commands/`.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Exit codes: what kind of failure it was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Code {
    /// Everything succeeded (and, for `check`/`diff`, nothing differs).
    Ok = 0,
    /// A stage failed, or `check`/`diff` found a difference.
    Failed = 1,
    /// The experiment, a lock file or the command line is invalid.
    Invalid = 2,
    /// Reading or writing files failed (disk full, permissions).
    Io = 3,
    /// Stopped by Ctrl-C.
    Interrupted = 130,
}

impl From<pipeline::session::Exit> for Code {
    fn from(e: pipeline::session::Exit) -> Self {
        match e {
            pipeline::session::Exit::Ok => Self::Ok,
            pipeline::session::Exit::Failed => Self::Failed,
            pipeline::session::Exit::Invalid => Self::Invalid,
            pipeline::session::Exit::Io => Self::Io,
            pipeline::session::Exit::Interrupted => Self::Interrupted,
        }
    }
}

#[derive(Parser)]
#[command(
    name = "lfd",
    version,
    about = "Learning from demonstration: experiment YAML → cached, reproducible artifacts",
    after_help = "Exit codes: 0 success, 1 a stage failed (or check/diff found a difference), 2 invalid experiment or usage, 3 file I/O error, 130 interrupted.\n\nExample:\n  lfd run experiments/mouse-3.yaml\n  lfd status experiments/mouse-3.yaml"
)]
pub struct Cli {
    /// Folder for outputs, run records and the cache (or $`LFD_ARTIFACTS`). Default: `artifacts/` in the project
    /// root, the nearest folder above the experiment (or the current folder) holding `.git` or `lfd.toml`; without
    /// one, the current folder when the experiment is inside it, else the experiment's folder.
    #[arg(long, global = true, env = "LFD_ARTIFACTS")]
    pub artifacts: Option<PathBuf>,
    #[command(subcommand)]
    pub command: Command,
}

/// Options shared by commands that load an experiment.
#[derive(clap::Args, Clone)]
pub struct ExpArgs {
    /// The experiment file.
    pub experiment: PathBuf,
    /// Override a value: `STAGE.PARAM=VALUE` or `params.NAME=VALUE` (YAML syntax; repeatable).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    /// Also allow reading data files from this folder, outside the project root (repeatable).
    /// The project root is the nearest folder above the experiment holding `.git` or `lfd.toml`.
    #[arg(long = "allow-read", value_name = "DIR")]
    pub allow_read: Vec<PathBuf>,
}

/// Where `lfd run` computes the stages that miss the cache.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Executor {
    /// This machine, `-j` threads.
    #[default]
    Local,
    /// Slurm jobs (`sbatch`), one per instance, sweep variants as job arrays; the cache must be on a filesystem
    /// every node sees (docs/slurm.md).
    Slurm,
}

/// `lfd run`'s cluster options.
#[derive(clap::Args, Clone, Debug)]
pub struct ClusterArgs {
    /// Where stages that miss the cache are computed.
    #[arg(long, value_enum, default_value = "local")]
    pub executor: Executor,
    /// The Slurm partition to submit to (default: the cluster's).
    #[arg(long)]
    pub partition: Option<String>,
    /// At most this many Slurm tasks of the run queued or running at once (default 64).
    #[arg(long)]
    pub max_jobs: Option<usize>,
}

#[derive(Subcommand, Clone, Debug)]
pub enum CacheAction {
    /// Copy this project's cache entries that verify, and their blobs, into DIR (made if missing).
    Push {
        /// The mirror folder.
        dir: PathBuf,
    },
    /// Copy the cache entries that verify, and their blobs, from a mirror folder or its http(s):// URL (a push
    /// writes the `index.json` that a pull over HTTP reads) into this project's cache.
    Pull {
        /// The mirror folder, or the URL it is served at.
        dir: PathBuf,
    },
}

#[derive(Subcommand)]
pub enum Command {
    /// Run an experiment: stages in dependency order, cached by content, independent ones in parallel.
    #[command(
        after_help = "Example:\n  lfd run experiments/mouse-3.yaml\n  lfd run experiments/mouse-3.yaml --set params.samples=300 -j 1"
    )]
    Run {
        #[command(flatten)]
        exp: ExpArgs,
        /// Worker threads (default: number of cores).
        #[arg(short = 'j', long)]
        jobs: Option<usize>,
        /// Let stages start the external programs the experiment names (a `command` fitness). Off by default, so
        /// an experiment from someone else's branch runs nothing but lfd.
        #[arg(long)]
        allow_commands: bool,
        #[command(flatten)]
        cluster: ClusterArgs,
    },
    /// Serve one task of a job file that `lfd run --executor slurm` submitted (what a Slurm job runs).
    #[command(hide = true)]
    Job {
        /// The job file (`array-N.json` in the run's Slurm folder).
        file: PathBuf,
        /// The task: the job array index (default `$SLURM_ARRAY_TASK_ID`).
        index: Option<usize>,
    },
    /// Check an experiment without running it; reports every problem at once.
    #[command(after_help = "Example:\n  lfd validate experiments/mouse-3.yaml --set gmm.components=4")]
    Validate {
        #[command(flatten)]
        exp: ExpArgs,
    },
    /// Which stages are up to date, and why the others would rerun.
    #[command(after_help = "Example:\n  lfd status experiments/mouse-3.yaml --set params.samples=300")]
    Status {
        #[command(flatten)]
        exp: ExpArgs,
    },
    /// A sweep as a table: one row per variant, its matrix values and the metrics of its latest run.
    #[command(
        after_help = "Example:\n  lfd run experiments/mouse-k-sweep.yaml\n  lfd table experiments/mouse-k-sweep.yaml --format markdown"
    )]
    Table {
        #[command(flatten)]
        exp: ExpArgs,
        #[arg(long, value_enum, default_value = "table")]
        format: crate::commands::table::Format,
    },
    /// The run history of an experiment: time, git commit, overrides, status; newest first.
    #[command(after_help = "Example:\n  lfd runs experiments/mouse-3.yaml")]
    Runs {
        #[command(flatten)]
        exp: ExpArgs,
    },
    /// Print the stage graph as text, Mermaid or DOT.
    #[command(after_help = "Example:\n  lfd dag experiments/mouse-3.yaml --format mermaid")]
    Dag {
        #[command(flatten)]
        exp: ExpArgs,
        #[arg(long, value_enum, default_value = "text")]
        format: crate::commands::dag::Format,
    },
    /// Print an artifact of the latest run as JSON on stdout (or a summary).
    #[command(
        after_help = "Example:\n  lfd show experiments/mouse-3.yaml aligned/demos --summary\n  lfd show artifacts/mouse-3/gmm/model.json"
    )]
    Show {
        /// The experiment file, or an artifact file (.json) to print.
        target: PathBuf,
        /// `STAGE` or `STAGE/OUTPUT` (with an experiment).
        artifact: Option<String>,
        /// Which variant of a sweep (its folder name, e.g. `gmm.components=2`).
        #[arg(long)]
        variant: Option<String>,
        /// Print the structure (keys, array shapes, number ranges) instead of the values.
        #[arg(long)]
        summary: bool,
    },
    /// Write the HTML report of the latest run (`artifacts/<experiment>/report.html`; `run` writes it too).
    #[command(after_help = "Example:\n  lfd report experiments/mouse-3.yaml")]
    Report {
        #[command(flatten)]
        exp: ExpArgs,
    },
    /// Re-derive an experiment from scratch (empty temporary cache) and compare every artifact with its lock file.
    #[command(
        after_help = "Exit 0 when everything matches (bit for bit, or within declared tolerances), 1 otherwise, 2 when the lock file is missing or invalid.\n\nExample:\n  lfd check experiments/mouse-3.yaml -j 1\n  lfd check experiments/mouse-3.yaml --keep /tmp/recheck"
    )]
    Check {
        #[command(flatten)]
        exp: ExpArgs,
        /// Worker threads (default: number of cores).
        #[arg(short = 'j', long)]
        jobs: Option<usize>,
        /// Keep the recomputed outputs in this folder.
        #[arg(long)]
        keep: Option<PathBuf>,
        /// Let stages start the external programs the experiment names (see `lfd run --help`).
        #[arg(long)]
        allow_commands: bool,
    },
    /// Compare two snapshots (lock files, run records, or experiments' latest runs), or a lock at a git revision with the working tree.
    #[command(
        after_help = "Exit 0 when no artifact differs beyond tolerance, 1 otherwise.\n\nExample:\n  lfd diff --rev main experiments/mouse-3.yaml --format markdown\n  lfd diff experiments/mouse-3.lock experiments/mouse-4.lock\n  lfd run experiments/mouse-4.yaml\n  lfd diff experiments/mouse-3.yaml experiments/mouse-4.yaml --html /tmp/side-by-side.html"
    )]
    Diff {
        /// Old snapshot: `.lock`, run record `.json`, or experiment `.yaml` (its latest run; with `--rev`, its lock).
        a: PathBuf,
        /// New snapshot (not with `--rev`).
        b: Option<PathBuf>,
        /// Compare the lock file at this git revision with the working tree's.
        #[arg(long)]
        rev: Option<String>,
        #[arg(long, value_enum, default_value = "table")]
        format: crate::commands::diff::Format,
        /// Also write an HTML page with each figure of A next to B.
        #[arg(long)]
        html: Option<PathBuf>,
    },
    /// Delete an experiment's outputs and run records (the cache stays; see `gc`).
    #[command(after_help = "Example:\n  lfd clean experiments/mouse-3.yaml")]
    Clean {
        /// The experiment file.
        experiment: PathBuf,
    },
    /// Delete cache entries that no experiment's latest run uses, and leftovers of killed runs.
    #[command(after_help = "Example:\n  lfd gc --dry-run")]
    Gc {
        /// Only list what would be deleted.
        #[arg(long)]
        dry_run: bool,
    },
    /// Copy verified cache entries to or from a mirror folder (a shared drive, CI's results), checked on both sides.
    #[command(
        after_help = "Example:\n  lfd cache push /mnt/team/lfd-cache\n  lfd cache pull /mnt/team/lfd-cache\n  lfd cache pull https://ci.example.org/lfd-cache/"
    )]
    Cache {
        #[command(subcommand)]
        action: CacheAction,
    },
    /// List stage kinds with their inputs, outputs and params.
    #[command(after_help = "Example:\n  lfd stages align\n  lfd stages --markdown")]
    Stages {
        /// Show only this kind.
        kind: Option<String>,
        /// Print the table of stage kinds that the README and ARCHITECTURE carry.
        #[arg(long, conflicts_with = "kind")]
        markdown: bool,
    },
    /// Write synthetic demonstration CSVs (deterministic for a seed).
    #[command(after_help = "Example:\n  lfd generate mouse --demos 3 --seed 1 --out experiments/data/my-demos")]
    Generate {
        #[arg(value_enum)]
        task: crate::commands::generate::Task,
        /// Number of demos (default 3; `rollover-timid` writes one).
        #[arg(long)]
        demos: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Obstacle height (obstacle tasks; metres for `nao-obstacle`).
        #[arg(long)]
        height: Option<f64>,
        /// Robot description for the Nao tasks.
        #[arg(long, default_value = "experiments/robots/nao.urdf")]
        robot: PathBuf,
        /// Obstacle tilt in radians (obstacle task).
        #[arg(long)]
        tilt: Option<f64>,
        /// Folder to write `demo-NN.csv` into.
        #[arg(long)]
        out: PathBuf,
        /// Replace `demo-NN.csv` files that already exist.
        #[arg(long)]
        force: bool,
    },
    /// Write demonstration CSVs as MCAP logs of ROS 2 messages (one `NAME.mcap` per `NAME.csv`).
    #[command(
        after_help = "Example:\n  lfd convert experiments/data/mouse-3/*.csv --out experiments/data/mouse-3-mcap"
    )]
    Convert {
        /// CSV files in `load_demos`' column convention, all with the same columns.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Folder to write the logs into.
        #[arg(long)]
        out: PathBuf,
        /// Chunk compression.
        #[arg(long, value_enum, default_value = "zstd")]
        chunks: ChunksArg,
        /// Replace logs that already exist.
        #[arg(long)]
        force: bool,
    },
    /// Draw demonstrations in the browser and see what lfd learns from them (a local page; Ctrl-C stops).
    #[command(after_help = "Example:\n  lfd record mouse --out experiments/data/my-demos")]
    Record {
        #[arg(value_enum)]
        task: RecordTask,
        /// Folder for the demos (`demo-NN.csv`) and the experiment that learns from them (`learn.yaml`).
        #[arg(long)]
        out: PathBuf,
        /// Port on 127.0.0.1 (default: a free one, printed).
        #[arg(long, default_value_t = 0)]
        port: u16,
        /// Worker threads for learning (default: number of cores).
        #[arg(short = 'j', long = "jobs")]
        jobs: Option<usize>,
    },
    /// Print the JSON Schema of experiment files (kept in `experiments/schema.json`).
    #[command(after_help = "Example:\n  lfd schema > experiments/schema.json")]
    Schema,
}

/// What the recorder records.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum RecordTask {
    /// The 2-D mouse task: start, file and bin.
    Mouse,
}

/// Chunk compression of written MCAP logs.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ChunksArg {
    Zstd,
    Lz4,
    Uncompressed,
}

/// The artifacts folder: given, or `artifacts/` in the project root of the command's experiment (so that results
/// do not depend on the folder lfd is started from), written relative to the current folder where it can be.
fn artifacts_dir(cli: &Cli) -> PathBuf {
    if let Some(dir) = &cli.artifacts {
        return dir.clone();
    }
    let is_yaml = |p: &std::path::Path| p.extension().is_some_and(|e| e == "yaml" || e == "yml");
    let experiment = match &cli.command {
        Command::Run { exp, .. }
        | Command::Validate { exp }
        | Command::Status { exp }
        | Command::Dag { exp, .. }
        | Command::Report { exp }
        | Command::Check { exp, .. }
        | Command::Table { exp, .. }
        | Command::Runs { exp } => Some(exp.experiment.clone()),
        Command::Show { target, .. } => Some(target.clone()).filter(|t| is_yaml(t)),
        Command::Diff { a, .. } => Some(a.clone()).filter(|t| is_yaml(t)),
        Command::Clean { experiment } => Some(experiment.clone()),
        Command::Record { out, .. } => Some(out.join("learn.yaml")),
        _ => None,
    };
    let root = experiment.and_then(|e| pipeline::paths::project_root(&e)).or_else(pipeline::paths::current_root);
    root.map_or_else(|| PathBuf::from("artifacts"), |r| pipeline::paths::relative_to_cwd(&r).join("artifacts"))
}

/// An experiment named without its file: `mouse-3` finds `mouse-3.yaml` or `experiments/mouse-3.yaml` when the
/// name itself is not a file.
fn resolve_experiment(p: &mut PathBuf) {
    if p.exists() || p.extension().is_some() {
        return;
    }
    let file = p.with_extension("yaml");
    let candidates = [file.clone(), PathBuf::from("experiments").join(&file)];
    if let Some(found) = candidates.into_iter().find(|c| c.is_file()) {
        *p = found;
    }
}

/// Parses arguments and runs the command.
pub fn run() -> anyhow::Result<Code> {
    let mut cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return Ok(if e.use_stderr() { Code::Invalid } else { Code::Ok });
        }
    };
    match &mut cli.command {
        Command::Run { exp, .. }
        | Command::Validate { exp }
        | Command::Status { exp }
        | Command::Dag { exp, .. }
        | Command::Report { exp }
        | Command::Check { exp, .. }
        | Command::Table { exp, .. }
        | Command::Runs { exp } => resolve_experiment(&mut exp.experiment),
        Command::Show { target, .. } => resolve_experiment(target),
        Command::Clean { experiment } => resolve_experiment(experiment),
        _ => {}
    }
    let registry = stages::registry();
    let ws = pipeline::exec::Workspace::new(artifacts_dir(&cli));
    match cli.command {
        Command::Run { exp, jobs, allow_commands, cluster } => {
            crate::commands::run::run(&registry, &ws, &exp, jobs, allow_commands, &cluster)
        }
        Command::Job { file, index } => crate::commands::job::run(&registry, &file, index),
        Command::Validate { exp } => crate::commands::validate::run(&registry, &exp),
        Command::Status { exp } => crate::commands::status::run(&registry, &ws, &exp),
        Command::Dag { exp, format } => crate::commands::dag::run(&registry, &exp, format),
        Command::Table { exp, format } => crate::commands::table::run(&registry, &ws, &exp, format),
        Command::Runs { exp } => crate::commands::runs::run(&registry, &ws, &exp),
        Command::Show { target, artifact, variant, summary } => {
            crate::commands::show::run(&registry, &ws, &target, artifact.as_deref(), variant.as_deref(), summary)
        }
        Command::Report { exp } => crate::commands::report::run(&registry, &ws, &exp),
        Command::Check { exp, jobs, keep, allow_commands } => crate::commands::check::run(
            &registry,
            &ws,
            &exp,
            &crate::commands::check::Options { jobs, keep: keep.as_deref(), allow_commands },
        ),
        Command::Diff { a, b, rev, format, html } => crate::commands::diff::run(
            &registry,
            &ws,
            &crate::commands::diff::Options {
                a: &a,
                b: b.as_deref(),
                rev: rev.as_deref(),
                format,
                html: html.as_deref(),
            },
        ),
        Command::Clean { experiment } => crate::commands::clean::run(&registry, &ws, &experiment),
        Command::Gc { dry_run } => crate::commands::gc::run(&ws, dry_run),
        Command::Cache { action } => crate::commands::cache::run(&ws, &action),
        Command::Stages { kind, markdown } => crate::commands::stages::run(&registry, kind.as_deref(), markdown),
        Command::Generate { task, demos, seed, height, robot, tilt, out, force } => {
            crate::commands::generate::run(&crate::commands::generate::Options {
                task,
                demos,
                seed,
                height,
                robot: &robot,
                tilt,
                out: &out,
                force,
            })
        }
        Command::Convert { files, out, chunks, force } => {
            crate::commands::convert::run(&crate::commands::convert::Options {
                files: &files,
                out: &out,
                chunks: match chunks {
                    ChunksArg::Zstd => stages::algo::robot_log::Chunks::Zstd,
                    ChunksArg::Lz4 => stages::algo::robot_log::Chunks::Lz4,
                    ChunksArg::Uncompressed => stages::algo::robot_log::Chunks::Uncompressed,
                },
                force,
            })
        }
        Command::Record { task: RecordTask::Mouse, out, port, jobs } => crate::commands::record::run(
            &registry,
            &ws,
            &crate::commands::record::Options {
                out: &out,
                port,
                jobs: jobs
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get))
                    .max(1),
            },
        ),
        Command::Schema => crate::commands::schema::run(&registry),
    }
}
