//! `heetr`: the thin command-line edge. Parsing, progress bars and wiring live here; the work lives
//! in the library crates.

mod bench;
mod collect;
mod data;
mod eval;
mod export;
mod import;
mod mixture;
mod progress;
mod score;
mod sweep;
mod train;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "heetr",
    version,
    about = "Heteromodal pretraining for robot manipulation"
)]
struct Cli {
    /// Log filter (tracing syntax), e.g. `info`, `heetr_data=debug`.
    #[arg(long, global = true, default_value = "warn", env = "HEETR_LOG")]
    log: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Inspect, validate and index episode files and datasets.
    #[command(subcommand)]
    Data(data::DataCmd),
    /// Roll scripted experts out in simulation and write MCAP episodes.
    #[command(subcommand)]
    Collect(collect::CollectCmd),
    /// Convert datasets of other tools (robomimic HDF5) into MCAP episodes.
    #[command(subcommand)]
    Import(import::ImportCmd),
    /// Write HEETR datasets in other tools' formats (LeRobot v3.0).
    #[command(subcommand)]
    Export(export::ExportCmd),
    /// Roll a trained policy (or the scripted expert) out in MuJoCo; report success over seeds.
    Eval(eval::EvalArgs),
    /// Pretrain on a p_D mixture of heteromodal datasets from a TOML config (configs/).
    Pretrain(train::TrainArgs),
    /// Fine-tune a pretrained checkpoint (--init) on a target dataset with frozen groups.
    Finetune(train::FinetuneArgs),
    /// Score checkpoints' losses on datasets they did not train on (held-out videos, a task's
    /// demos): L_A, L_V and L_V against copying the current embedding.
    Score(score::ScoreArgs),
    /// Time the model's training and policy steps on a device (random inputs; JSON lines).
    Bench(bench::BenchArgs),
    /// Run a grid of pretrainings and fine-tune + eval cells (local or Slurm), idempotently.
    #[command(subcommand)]
    Sweep(sweep::SweepCmd),
}

fn main() {
    heetr_kernels::retain_freed_memory();
    // HEETR_KERNELS=burn: burn's own ops instead of HEETR's CPU kernels (an A/B of the kernels).
    if let Err(e) = heetr_kernels::set_kernels_from_env() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(&cli.log))
        .with_writer(std::io::stderr)
        .init();
    let result = match cli.cmd {
        Cmd::Data(cmd) => data::run(cmd),
        Cmd::Collect(cmd) => collect::run(cmd),
        Cmd::Import(cmd) => import::run(cmd),
        Cmd::Export(cmd) => export::run(cmd),
        Cmd::Eval(args) => eval::run(args),
        Cmd::Pretrain(args) => train::pretrain(args),
        Cmd::Finetune(args) => train::finetune(args),
        Cmd::Score(args) => score::run(args),
        Cmd::Sweep(cmd) => sweep::run(cmd),
        Cmd::Bench(args) => bench::run(args),
    };
    if let Err(err) = result {
        // One clear message, no backtrace: user mistakes are not crashes.
        eprintln!("error: {err:#}");
        std::process::exit(exit_code(&err));
    }
}

/// Exit 1 for "the data has problems" (validate), 128 + N for a training run that a signal
/// stopped after checkpointing, 2 for everything else.
fn exit_code(err: &anyhow::Error) -> i32 {
    if err.downcast_ref::<data::ProblemsFound>().is_some() {
        1
    } else if let Some(train::Stopped(_, code)) = err.downcast_ref() {
        *code
    } else {
        2
    }
}
