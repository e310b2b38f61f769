//! `actor-reasoner`: the user's command line. Thin: every command is library code.

mod bench_cmd;
mod calibrate;
mod cosim_cmd;
mod eval;
mod intent_cmd;
mod launch_cmd;
mod memory_cmd;
mod models_cmd;
mod monitor_cmd;
mod ppo_cmd;
mod reason_cmd;
mod record_cmd;
mod report_cmd;
mod router_cmd;
mod train_cmd;

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "actor-reasoner",
    version,
    about = "Actor-Reasoner: simulate, evaluate and benchmark AV-human interaction"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum ScenarioArg {
    Intersection,
    Roundabout,
    Merge,
    All,
}

impl ScenarioArg {
    pub fn kinds(self) -> Vec<ipc_schema::ScenarioKind> {
        use ipc_schema::ScenarioKind as K;
        match self {
            ScenarioArg::Intersection => vec![K::Intersection],
            ScenarioArg::Roundabout => vec![K::Roundabout],
            ScenarioArg::Merge => vec![K::Merge],
            ScenarioArg::All => vec![K::Intersection, K::Roundabout, K::Merge],
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate AV policies over seeded episodes and summarise the paper's metrics.
    Eval(eval::EvalArgs),
    /// Co-simulation with Eclipse SUMO: SUMO's humans, our policy driving the AV; the
    /// paper's metrics, with SUMO's own SSM device beside our PET.
    Cosim(cosim_cmd::CosimArgs),
    /// The paper's tables and figures as markdown from the runs of `eval --results DIR`.
    Report(report_cmd::ReportArgs),
    /// Fit the humans' safety weight and rationality (maximum-entropy IRL) from trajectories.
    Calibrate(calibrate::CalibrateArgs),
    /// Build the Actor's memory: the Reasoner drives simulated encounters (resumable).
    Train(train_cmd::TrainArgs),
    /// One Reasoner verdict per scene of a scene file (labelled cases: with agreement).
    Reason(reason_cmd::ReasonArgs),
    /// What a human's words mean: intent, confidence and time.
    Understand(intent_cmd::UnderstandArgs),
    /// Train and evaluate the instruction intent model.
    Intent {
        #[command(subcommand)]
        what: intent_cmd::IntentCommand,
    },
    /// Install and check the default models.
    Models {
        #[command(subcommand)]
        what: models_cmd::ModelsCommand,
    },
    /// The learned baseline: train the PPO policy, evaluate a policy file.
    Ppo {
        #[command(subcommand)]
        what: ppo_cmd::PpoCommand,
    },
    /// Inspect and move memory files.
    Memory {
        #[command(subcommand)]
        what: memory_cmd::MemoryCommand,
    },
    /// The README's main job: the full multi-process stack on simulated intersections,
    /// decisions and eHMI messages printed as they happen (fetches models, builds a memory).
    Demo(launch_cmd::DemoArgs),
    /// Start the stack's services as separate processes and supervise them.
    Launch(launch_cmd::LaunchArgs),
    /// Latency of the running stack hop by hop (`--launch`: of a simulated run it starts).
    Profile(launch_cmd::ProfileArgs),
    /// Live terminal view of a vehicle over zenoh: the scene from above, verdicts, actions,
    /// eHMI, latencies and service health (read-only).
    Monitor(monitor_cmd::MonitorArgs),
    /// Record a vehicle's zenoh topics into an MCAP file (Foxglove, ROS 2 tools open it).
    Record(record_cmd::RecordArgs),
    /// Republish an MCAP recording on zenoh, at the recorded pace or faster.
    Replay(record_cmd::ReplayArgs),
    /// A zenoh router from a configuration file (TLS, logins, access control): how monitors
    /// on another site reach vehicles (deploy/zenoh/router.json5).
    Router(router_cmd::RouterArgs),
    /// Generate the logins for remote access (one per vehicle; passwords generated, files 0600).
    Credentials {
        #[command(subcommand)]
        what: router_cmd::CredentialsCommand,
    },
    /// Run one service of the stack in this process (what `launch` and the `ar-*` binaries run).
    Service {
        /// The service: perception, reasoner, actor, actuation, world or bridge.
        #[arg(value_enum)]
        name: stack::service::ServiceName,
        /// The stack's TOML configuration.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Simulator throughput: episodes per second on one core and on all cores.
    Sim(bench_cmd::BenchSimArgs),
    /// Actor retrieval latency against memory size, partitioned and not, tree and linear scan.
    Retrieval(bench_cmd::BenchRetrievalArgs),
    /// Sentence-embedding latency of the default embedder.
    Embedder(bench_cmd::BenchEmbedderArgs),
    /// Prefill and decode speed of a GGUF model, as shipped and re-quantized.
    Llm(bench_cmd::BenchLlmArgs),
    /// Verdict latency of the Reasoner in both modes, against the naive path (no prefix cache,
    /// weights as shipped) in the same run.
    Reasoner(bench_cmd::BenchReasonerArgs),
    /// The whole stack on simulated encounters for an hour or more, each process's memory
    /// sampled every minute (not part of the tests).
    Soak(launch_cmd::SoakArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    // Log lines would scribble over the monitor's screen: it logs only when RUST_LOG asks.
    let default_filter = match cli.command {
        Command::Monitor(_) => "off",
        _ => "info,hnsw_rs=warn,anndists=warn",
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter)),
        )
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Command::Eval(args) => eval::run(args),
        Command::Cosim(args) => cosim_cmd::run(args),
        Command::Report(args) => report_cmd::run(args),
        Command::Demo(args) => launch_cmd::demo(args),
        Command::Launch(args) => launch_cmd::launch(args),
        Command::Profile(args) => launch_cmd::profile(args),
        Command::Monitor(args) => monitor_cmd::run(args),
        Command::Record(args) => record_cmd::run_record(args),
        Command::Replay(args) => record_cmd::run_replay(args),
        Command::Router(args) => router_cmd::run(args),
        Command::Credentials { what } => router_cmd::credentials(what),
        Command::Service { name, config } => {
            let config = stack::config::StackConfig::load_or_default(config.as_deref())?;
            run_service(name, &config).map_err(|e| anyhow::anyhow!("{} failed: {e}", name.binary()))
        }
        Command::Calibrate(args) => calibrate::run(args),
        Command::Memory { what } => memory_cmd::run(what),
        Command::Ppo { what } => ppo_cmd::run(what),
        Command::Reason(args) => reason_cmd::run(args),
        Command::Train(args) => train_cmd::run(args),
        Command::Intent { what } => intent_cmd::run(what),
        Command::Understand(args) => intent_cmd::understand(args),
        Command::Models { what } => models_cmd::run(what),
        Command::Bench { what } => match what {
            BenchCommand::Sim(args) => bench_cmd::run_sim(args),
            BenchCommand::Retrieval(args) => bench_cmd::run_retrieval(args),
            BenchCommand::Embedder(args) => bench_cmd::run_embedder(args),
            BenchCommand::Llm(args) => bench_cmd::run_llm(args),
            BenchCommand::Reasoner(args) => bench_cmd::run_reasoner(args),
            BenchCommand::Soak(args) => launch_cmd::soak(args),
        },
    }
}

/// Runs one service of the stack in this process, as its `ar-*` binary would.
fn run_service(
    name: stack::service::ServiceName,
    config: &stack::config::StackConfig,
) -> Result<(), stack::service::ServiceError> {
    use stack::service::ServiceName;
    match name {
        ServiceName::Perception => ar_perception::run(config),
        ServiceName::Reasoner => ar_reasoner::run(config),
        ServiceName::Actor => ar_actor::run(config),
        ServiceName::Actuation => ar_actuation::run(config),
        ServiceName::World => ar_world::run(config),
        ServiceName::Bridge => ar_bridge::run(config),
    }
}

/// The `q` quantile of `samples` (sorted in place), in the samples' unit.
pub fn quantile_of(samples: &mut [f64], q: f64) -> f64 {
    samples.sort_by(f64::total_cmp);
    sim::metrics::quantile(samples, q)
}

/// Where to write something, creating parent directories.
pub fn prepare_output(path: &std::path::Path) -> Result<PathBuf> {
    if let Some(parent) = path.parent()
        && !parent.as_os_str().is_empty()
    {
        std::fs::create_dir_all(parent)
            .map_err(|e| anyhow::anyhow!("cannot create directory {}: {e}", parent.display()))?;
    }
    Ok(path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every subcommand and every flag says what it is for (`--help` is the user's manual).
    #[test]
    fn every_subcommand_and_flag_has_a_help_text() {
        fn missing(command: &clap::Command, path: &str, out: &mut Vec<String>) {
            let path = format!("{path} {}", command.get_name());
            if command.get_about().is_none() && !path.trim().eq("actor-reasoner") {
                out.push(format!("{path}: no about"));
            }
            for arg in command.get_arguments() {
                let id = arg.get_id().as_str();
                if id != "help" && id != "version" && arg.get_help().is_none() {
                    out.push(format!("{path} --{id}: no help"));
                }
            }
            for sub in command.get_subcommands() {
                if sub.get_name() != "help" {
                    missing(sub, &path, out);
                }
            }
        }
        let mut out = Vec::new();
        missing(&super::Cli::command(), "", &mut out);
        assert!(out.is_empty(), "{}", out.join("\n"));
    }
}
