//! `actor-reasoner profile`: latency of the running stack, hop by hop, from the time stamps
//! every message carries (CLOCK_MONOTONIC, one clock for the host's processes).
//!
//! It subscribes to `command`, `actuation` and `verdict` like any other process. With
//! `--launch` it first starts the whole stack and the simulator itself (as `demo` does), so
//! one command measures the chain while the Reasoner is busy on the same cores. With
//! `--recording` it reads the hops from an MCAP recording instead.

use crate::error::{Context, LaunchError, Result};
use crate::supervisor::{Supervisor, install_stop_handler, stop_requested};
use ipc_schema::{ActorCommand, ActuationState, HopStage, HopTrace, ReasonerVerdict};
use plotters::prelude::*;
use stack::service::ServiceName;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What `profile` watches.
#[derive(Clone, Debug)]
pub struct ProfileOptions {
    /// The running stack's configuration (ignored with `launch`).
    pub config: Option<PathBuf>,
    /// Start the stack and the simulator first, profile the whole simulated run, stop them.
    pub launch: bool,
    /// With `launch`: simulated episodes.
    pub episodes: u64,
    /// Without `launch`: how long to listen.
    pub seconds: f64,
    /// The latency plot (SVG).
    pub plot: PathBuf,
    /// With `launch`: perception, Actor and actuation at SCHED_FIFO priorities.
    pub realtime: bool,
    /// Profile a recording instead of a running stack.
    pub recording: Option<PathBuf>,
    /// With `launch`: where the run's config and logs go.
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
        let q = |v: &mut Vec<f64>, q| {
            v.sort_by(f64::total_cmp);
            sim::metrics::quantile(v, q)
        };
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

fn plot_error(e: impl std::fmt::Debug) -> LaunchError {
    LaunchError::Failed(format!("plot: {e:?}"))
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
    evaluation::prepare_output(path)?;
    let root = SVGBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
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
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("microseconds (log)")
        .y_desc("fraction of messages")
        .draw()
        .map_err(plot_error)?;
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
            .map_err(plot_error)?
            .label(s.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

/// Every hop series, fed message by message (live from iceoryx2 or from a recording).
struct Profile {
    perception: Series,
    to_actor: Series,
    actor: Series,
    retrieval: Series,
    chain: Series,
    to_actuation: Series,
    end_to_end: Series,
    reasoning: Series,
    intervals: Series,
    last_command_at: Option<u64>,
    commands_seen: u64,
}

impl Profile {
    fn new() -> Self {
        Self {
            perception: Series::new("scene data age (since its last CAM)"),
            to_actor: Series::new("scene -> Actor (iceoryx2)"),
            actor: Series::new("Actor: scene in -> command out"),
            retrieval: Series::new("retrieval itself"),
            chain: Series::new("scene -> command, retrieval excluded"),
            to_actuation: Series::new("command -> actuation (iceoryx2)"),
            end_to_end: Series::new("scene -> actuation out"),
            reasoning: Series::new("Reasoner: scene in -> verdict out"),
            intervals: Series::new("interval between commands"),
            last_command_at: None,
            commands_seen: 0,
        }
    }

    fn command(&mut self, c: &ActorCommand) {
        let t = &c.header.trace;
        self.perception
            .push_between(t, HopStage::V2vReceived, HopStage::ScenePublished);
        self.to_actor
            .push_between(t, HopStage::ScenePublished, HopStage::ActorReceived);
        self.actor
            .push_between(t, HopStage::ActorReceived, HopStage::CommandPublished);
        if let (Some(a), Some(b)) = (
            t.at(HopStage::ScenePublished),
            t.at(HopStage::CommandPublished),
        ) {
            self.chain
                .us
                .push(b.saturating_sub(a).saturating_sub(c.retrieval_time_ns) as f64 / 1e3);
            if let Some(last) = self.last_command_at {
                self.intervals.us.push(b.saturating_sub(last) as f64 / 1e3);
            }
            self.last_command_at = Some(b);
        }
        if c.retrieval_time_ns > 0 {
            self.retrieval.us.push(c.retrieval_time_ns as f64 / 1e3);
        }
        self.commands_seen += 1;
    }

    fn actuation(&mut self, a: &ActuationState) {
        let t = &a.header.trace;
        self.to_actuation
            .push_between(t, HopStage::CommandPublished, HopStage::ActuationReceived);
        self.end_to_end
            .push_between(t, HopStage::ScenePublished, HopStage::ActuationPublished);
    }

    fn verdict(&mut self, v: &ReasonerVerdict) {
        self.reasoning.push_between(
            &v.header.trace,
            HopStage::ReasonerReceived,
            HopStage::VerdictPublished,
        );
    }

    /// The table, the sustained rate, and the plot.
    fn report(mut self, plot_path: &Path, out: &mut dyn Write) -> Result<()> {
        // The rate while the Actor is at work: gaps between episodes (no scenes) left out.
        let active: Vec<f64> = self
            .intervals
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
        writeln!(
            out,
            "\n| hop | messages | p50 | p90 | p99 | max |\n|---|---|---|---|---|---|"
        )?;
        for s in [
            &mut self.perception,
            &mut self.to_actor,
            &mut self.actor,
            &mut self.retrieval,
            &mut self.chain,
            &mut self.to_actuation,
            &mut self.end_to_end,
            &mut self.reasoning,
            &mut self.intervals,
        ] {
            writeln!(out, "{}", s.row())?;
        }
        writeln!(
            out,
            "\nActor: {} commands, {rate_hz:.1} Hz sustained while scenes flowed; {late} of {} intervals over 15 ms",
            self.commands_seen,
            active.len()
        )?;
        plot(
            plot_path,
            &[
                &self.chain,
                &self.retrieval,
                &self.to_actor,
                &self.to_actuation,
                &self.end_to_end,
                &self.reasoning,
            ],
        )?;
        writeln!(out, "plot: {}", plot_path.display())?;
        Ok(())
    }
}

/// A recorded JSON mirror back to its payload (whose validation it passes).
fn decode<T: ipc_schema::TopicPayload>(data: &[u8]) -> Result<T, String> {
    let json: T::Json = serde_json::from_slice(data).map_err(|e| e.to_string())?;
    T::from_json(&json).map_err(|e| e.to_string())
}

/// The same table from a recording (`record`): every hop the messages carry. A recording made
/// through the bridge holds at most 20 commands a second, so its intervals say so; one made
/// with `record --local` holds every message.
fn from_recording(path: &Path, plot_path: &Path, out: &mut dyn Write) -> Result<()> {
    use ipc_schema::TopicId;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| LaunchError::Failed(format!("{}: not an MCAP file: {e}", path.display())))?;
    let mut profile = Profile::new();
    let mut unreadable = 0u64;
    for message in stream {
        let message =
            message.map_err(|e| LaunchError::Failed(format!("{}: {e}", path.display())))?;
        let topic = message.channel.topic.rsplit('/').next().unwrap_or_default();
        let parsed: Result<(), String> = match TopicId::from_key(topic) {
            Some(TopicId::Command) => {
                decode::<ActorCommand>(&message.data).map(|c| profile.command(&c))
            }
            Some(TopicId::Actuation) => {
                decode::<ActuationState>(&message.data).map(|a| profile.actuation(&a))
            }
            Some(TopicId::Verdict) => {
                decode::<ReasonerVerdict>(&message.data).map(|v| profile.verdict(&v))
            }
            _ => Ok(()),
        };
        if let Err(e) = parsed {
            unreadable += 1;
            tracing::warn!("{}: skipping a {topic} message: {e}", path.display());
        }
    }
    writeln!(
        out,
        "profile of {} ({unreadable} messages unreadable; a recording made through the bridge holds at most [bridge] max_rate_hz commands a second, one made with `record --local` every one)",
        path.display()
    )?;
    profile.report(plot_path, out)
}

/// Profiles what `args` say, reporting on `out`; `exe` runs the services (`exe service NAME`)
/// when the stack is launched here.
pub fn run(args: &ProfileOptions, exe: &Path, out: &mut dyn Write) -> Result<()> {
    if let Some(recording) = &args.recording {
        return from_recording(recording, &args.plot, out);
    }
    install_stop_handler();
    let mut supervisor = None;
    let config = if args.launch {
        let (path, config) = crate::demo::prepare_simulated_run(
            &crate::demo::RunPlan {
                out: args.out.clone(),
                memory: crate::demo::DEFAULT_MEMORY.into(),
                episodes: args.episodes,
                seed: 1,
                hvs: 1,
                speed: 1.0,
                humans: ipc_schema::HumanPopulation::Reference,
                train_episodes: 8,
                realtime: args.realtime,
                encounter: None,
            },
            out,
        )?;
        let mut s = Supervisor::new(exe, Some(path), &args.out, 0)?;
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
    writeln!(
        out,
        "profiling {} (prefix {:?}) ...",
        config.ipc.vehicle, config.ipc.prefix
    )?;
    let mut profile = Profile::new();
    let started = Instant::now();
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
        commands.drain(|c| profile.command(&c))?;
        actuation.drain(|a| profile.actuation(&a))?;
        verdicts.drain(|v| profile.verdict(&v))?;
    }
    if let Some(s) = supervisor.as_mut() {
        s.stop(Duration::from_secs(5));
    }
    profile.report(&args.plot, out)
}
