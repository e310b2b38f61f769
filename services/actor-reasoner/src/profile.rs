//! `actor-reasoner profile`: latency of the running stack, hop by hop, from the time stamps
//! every message carries (CLOCK_MONOTONIC, one clock for the host's processes).
//!
//! It subscribes to `command`, `actuation` and `verdict` like any other process. With
//! `--launch` it first starts the whole stack and the simulator itself (as `demo` does), so
//! one command measures the chain while the Reasoner is busy on the same cores.

use crate::launch::{Supervisor, install_stop_handler, stop_requested};
use anyhow::{Context, Result, anyhow};
use clap::Args;
use ipc_schema::{ActorCommand, ActuationState, HopStage, HopTrace, ReasonerVerdict};
use plotters::prelude::*;
use stack::service::ServiceName;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct ProfileArgs {
    /// The stack's TOML configuration (the running stack's; ignored with --launch).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Start the stack and the simulator first, profile the whole simulated run, stop them.
    #[arg(long)]
    pub launch: bool,
    /// With --launch: simulated episodes.
    #[arg(long, default_value_t = 3)]
    pub episodes: u64,
    /// Without --launch: how long to listen.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Latency plot (SVG).
    #[arg(long, default_value = "out/profile/latency.svg")]
    pub plot: PathBuf,
    /// With --launch: perception, Actor and actuation at SCHED_FIFO priorities.
    #[arg(long)]
    pub realtime: bool,
    /// With --launch: where the run's config and logs go.
    #[arg(long, default_value = "out/profile")]
    pub out: PathBuf,
}

/// Samples of one hop, in microseconds.
struct Series {
    name: &'static str,
    us: Vec<f64>,
}

impl Series {
    fn new(name: &'static str) -> Self {
        Self {
            name,
            us: Vec::new(),
        }
    }

    fn push_between(&mut self, trace: &HopTrace, from: HopStage, to: HopStage) {
        if let (Some(a), Some(b)) = (trace.at(from), trace.at(to))
            && b >= a
        {
            self.us.push((b - a) as f64 / 1e3);
        }
    }

    fn row(&mut self) -> String {
        if self.us.is_empty() {
            return format!("| {} | 0 | - | - | - | - |", self.name);
        }
        let n = self.us.len();
        let q = |v: &mut Vec<f64>, q| crate::quantile_of(v, q);
        let (p50, p90, p99) = (
            q(&mut self.us, 0.5),
            q(&mut self.us, 0.9),
            q(&mut self.us, 0.99),
        );
        let max = self.us.iter().copied().fold(0.0, f64::max);
        format!(
            "| {} | {n} | {} | {} | {} | {} |",
            self.name,
            fmt_us(p50),
            fmt_us(p90),
            fmt_us(p99),
            fmt_us(max)
        )
    }
}

fn fmt_us(us: f64) -> String {
    if us >= 10_000.0 {
        format!("{:.0} ms", us / 1e3)
    } else if us >= 1_000.0 {
        format!("{:.2} ms", us / 1e3)
    } else {
        format!("{us:.1} us")
    }
}

fn plot(path: &std::path::Path, series: &[&Series]) -> Result<()> {
    crate::prepare_output(path)?;
    let root = SVGBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e:?}"))?;
    let max_us = series
        .iter()
        .flat_map(|s| s.us.iter().copied())
        .fold(10.0, f64::max)
        * 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Actor-Reasoner stack: latency per hop (CDF)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((0.1f64..max_us).log_scale(), 0f64..1f64)
        .map_err(|e| anyhow!("plot: {e:?}"))?;
    chart
        .configure_mesh()
        .x_desc("microseconds (log)")
        .y_desc("fraction of messages")
        .draw()
        .map_err(|e| anyhow!("plot: {e:?}"))?;
    let colours = [
        BLUE,
        RED,
        GREEN,
        MAGENTA,
        CYAN,
        BLACK,
        RGBColor(230, 150, 20),
    ];
    for (i, s) in series.iter().enumerate() {
        if s.us.is_empty() {
            continue;
        }
        let mut sorted = s.us.clone();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len() as f64;
        let colour = colours[i % colours.len()];
        chart
            .draw_series(LineSeries::new(
                sorted
                    .iter()
                    .enumerate()
                    .map(|(k, v)| (v.max(0.1), (k + 1) as f64 / n)),
                colour.stroke_width(2),
            ))
            .map_err(|e| anyhow!("plot: {e:?}"))?
            .label(s.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| anyhow!("plot: {e:?}"))?;
    root.present().map_err(|e| anyhow!("plot: {e:?}"))?;
    Ok(())
}

pub fn run(args: ProfileArgs) -> Result<()> {
    install_stop_handler();
    let mut supervisor = None;
    let config = if args.launch {
        let (path, config) = crate::demo::prepare_simulated_run(&crate::demo::RunPlan {
            out: args.out.clone(),
            memory: crate::demo::DEFAULT_MEMORY.into(),
            episodes: args.episodes,
            seed: 1,
            hvs: 1,
            speed: 1.0,
            train_episodes: 8,
            realtime: args.realtime,
        })?;
        let mut s = Supervisor::new(Some(path), &args.out, 0)?;
        for name in ServiceName::STACK {
            s.start(name)?;
        }
        s.wait_ready(Duration::from_secs(300))?;
        supervisor = Some(s);
        config
    } else {
        stack::config::StackConfig::load_or_default(args.config.as_deref())?
    };
    let ipc = stack::ipc::Ipc::open("profile", &config.ipc_settings())?;
    let commands = ipc.reader::<ActorCommand>()?;
    let actuation = ipc.reader::<ActuationState>()?;
    let verdicts = ipc.reader::<ReasonerVerdict>()?;
    if let Some(s) = supervisor.as_mut() {
        s.start(ServiceName::World)?;
    }
    println!(
        "profiling {} (prefix {:?}) ...",
        config.ipc.vehicle, config.ipc.prefix
    );
    let mut perception = Series::new("scene data age (since its last CAM)");
    let mut to_actor = Series::new("scene -> Actor (iceoryx2)");
    let mut actor = Series::new("Actor: scene in -> command out");
    let mut retrieval = Series::new("retrieval itself");
    let mut chain = Series::new("scene -> command, retrieval excluded");
    let mut to_actuation = Series::new("command -> actuation (iceoryx2)");
    let mut end_to_end = Series::new("scene -> actuation out");
    let mut reasoning = Series::new("Reasoner: scene in -> verdict out");
    let mut intervals = Series::new("interval between commands");
    let started = Instant::now();
    let mut last_command_at: Option<u64> = None;
    let mut commands_seen = 0u64;
    loop {
        if stop_requested() {
            break;
        }
        let done = match supervisor.as_mut() {
            Some(s) => s.poll()?.is_some(),
            None => started.elapsed().as_secs_f64() >= args.seconds,
        };
        if done {
            break;
        }
        // A reader, not a listener: watching must not add a process for the chain to wake.
        ipc.sleep(Duration::from_millis(20));
        commands.drain(|c| {
            let t = &c.header.trace;
            perception.push_between(t, HopStage::V2vReceived, HopStage::ScenePublished);
            to_actor.push_between(t, HopStage::ScenePublished, HopStage::ActorReceived);
            actor.push_between(t, HopStage::ActorReceived, HopStage::CommandPublished);
            if let (Some(a), Some(b)) = (
                t.at(HopStage::ScenePublished),
                t.at(HopStage::CommandPublished),
            ) {
                chain
                    .us
                    .push(b.saturating_sub(a).saturating_sub(c.retrieval_time_ns) as f64 / 1e3);
                if let Some(last) = last_command_at {
                    intervals.us.push(b.saturating_sub(last) as f64 / 1e3);
                }
                last_command_at = Some(b);
            }
            if c.retrieval_time_ns > 0 {
                retrieval.us.push(c.retrieval_time_ns as f64 / 1e3);
            }
            commands_seen += 1;
        })?;
        actuation.drain(|a| {
            let t = &a.header.trace;
            to_actuation.push_between(t, HopStage::CommandPublished, HopStage::ActuationReceived);
            end_to_end.push_between(t, HopStage::ScenePublished, HopStage::ActuationPublished);
        })?;
        verdicts.drain(|v| {
            reasoning.push_between(
                &v.header.trace,
                HopStage::ReasonerReceived,
                HopStage::VerdictPublished,
            );
        })?;
    }
    if let Some(s) = supervisor.as_mut() {
        s.stop(Duration::from_secs(5));
    }
    // The rate while the Actor is at work: gaps between episodes (no scenes) left out.
    let active: Vec<f64> = intervals
        .us
        .iter()
        .copied()
        .filter(|us| *us < 500_000.0)
        .collect();
    let rate_hz = if active.is_empty() {
        0.0
    } else {
        active.len() as f64 / (active.iter().sum::<f64>() / 1e6)
    };
    let late = active.iter().filter(|us| **us > 15_000.0).count();
    println!("\n| hop | messages | p50 | p90 | p99 | max |\n|---|---|---|---|---|---|");
    for s in [
        &mut perception,
        &mut to_actor,
        &mut actor,
        &mut retrieval,
        &mut chain,
        &mut to_actuation,
        &mut end_to_end,
        &mut reasoning,
        &mut intervals,
    ] {
        println!("{}", s.row());
    }
    println!(
        "\nActor: {commands_seen} commands, {rate_hz:.1} Hz sustained while scenes flowed; {late} of {} intervals over 15 ms",
        active.len()
    );
    plot(
        &args.plot,
        &[
            &chain,
            &retrieval,
            &to_actor,
            &to_actuation,
            &end_to_end,
            &reasoning,
        ],
    )
    .with_context(|| format!("writing {}", args.plot.display()))?;
    println!("plot: {}", args.plot.display());
    Ok(())
}
