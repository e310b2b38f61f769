//! The soak: the whole stack on simulated encounters, at its 100 Hz, for an hour or more, each
//! process's resident memory (VmRSS from /proc, and RssAnon: its anonymous part, which page
//! reclaim does not shrink, so a leak shows there without the page cache's noise) sampled
//! every minute. Memory that grows with
//! time is a leak a car would carry to its next restart; the soak reports each process's
//! growth from the end of a warm-up (models loaded, caches filled) to the end of the run.

use crate::demo::{RunPlan, prepare_simulated_run};
use crate::error::{Context, Result, bail};
use crate::supervisor::{Supervisor, install_stop_handler, stop_requested};
use stack::service::ServiceName;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub struct SoakPlan {
    pub run: RunPlan,
    pub minutes: u64,
    /// Samples before this are the warm-up: growth is measured from the first after it.
    pub warm_up_minutes: u64,
    pub sample_every: Duration,
    /// One row per sample: minute, service, pid, restarts, VmRSS and RssAnon in kB.
    pub csv: PathBuf,
}

/// (VmRSS, RssAnon) of `pid` in kB.
fn rss_kb(pid: u32) -> Option<(u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))?
            .split_whitespace()
            .next()?
            .parse()
            .ok()
    };
    Some((field("VmRSS:")?, field("RssAnon:")?))
}

/// What one service's memory did.
#[derive(Debug, Default)]
struct Series {
    /// (minute, VmRSS kB, RssAnon kB) per sample.
    samples: Vec<(f64, u64, u64)>,
    restarts: u32,
}

impl Series {
    /// (kB at the first sample after the warm-up, kB at the end, growth in %), of VmRSS
    /// (`anonymous` false) or RssAnon.
    fn growth(&self, warm_up_minutes: f64, anonymous: bool) -> Option<(u64, u64, f64)> {
        let pick = |s: &(f64, u64, u64)| if anonymous { s.2 } else { s.1 };
        let start = pick(self.samples.iter().find(|s| s.0 >= warm_up_minutes)?);
        let end = pick(self.samples.last()?);
        Some((
            start,
            end,
            100.0 * (end as f64 - start as f64) / start.max(1) as f64,
        ))
    }
}

fn sample(
    supervisor: &Supervisor,
    minute: f64,
    series: &mut BTreeMap<&'static str, Series>,
    csv: &mut dyn Write,
) -> Result<()> {
    for (name, pid, restarts) in supervisor.running() {
        let Some((rss, anon)) = rss_kb(pid) else {
            continue;
        };
        let s = series.entry(name.binary()).or_default();
        s.samples.push((minute, rss, anon));
        s.restarts = restarts;
        writeln!(
            csv,
            "{minute:.1},{},{pid},{restarts},{rss},{anon}",
            name.binary()
        )?;
    }
    csv.flush()?;
    Ok(())
}

/// Runs the soak; the report goes to `out`, the samples to `plan.csv`.
pub fn run(plan: &SoakPlan, exe: &Path, out: &mut dyn Write) -> Result<()> {
    install_stop_handler();
    let (config_path, _) = prepare_simulated_run(&plan.run, out)?;
    let mut supervisor = Supervisor::new(exe, Some(config_path), &plan.run.out, 0)?;
    for name in ServiceName::STACK {
        supervisor.start(name)?;
    }
    supervisor.wait_ready(Duration::from_secs(300))?;
    supervisor.start(ServiceName::World)?;
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&plan.csv)
            .with_context(|| format!("creating {}", plan.csv.display()))?,
    );
    writeln!(csv, "minute,service,pid,restarts,vm_rss_kb,rss_anon_kb")?;
    writeln!(
        out,
        "soak: {} minutes, memory sampled every {:?} into {}",
        plan.minutes,
        plan.sample_every,
        plan.csv.display()
    )?;
    let started = Instant::now();
    let total = Duration::from_secs(plan.minutes * 60);
    let mut series = BTreeMap::new();
    let mut next_sample = started;
    while started.elapsed() < total {
        if stop_requested() {
            bail!("stopped by request");
        }
        if let Some(status) = supervisor.poll()? {
            bail!("the simulator ended ({status}) before the soak did: give it more episodes");
        }
        if Instant::now() >= next_sample {
            let minute = started.elapsed().as_secs_f64() / 60.0;
            sample(&supervisor, minute, &mut series, &mut csv)?;
            let line: Vec<String> = series
                .iter()
                .filter_map(|(n, s)| {
                    let last = s.samples.last()?;
                    Some(format!(
                        "{n} {} MB ({} anon)",
                        last.1 / 1_024,
                        last.2 / 1_024
                    ))
                })
                .collect();
            writeln!(out, "  minute {minute:5.1}: {}", line.join(", "))?;
            next_sample += plan.sample_every;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    sample(
        &supervisor,
        started.elapsed().as_secs_f64() / 60.0,
        &mut series,
        &mut csv,
    )?;
    supervisor.stop(Duration::from_secs(5));
    report(&series, plan.warm_up_minutes as f64, out)
}

fn report(
    series: &BTreeMap<&'static str, Series>,
    warm_up_minutes: f64,
    out: &mut dyn Write,
) -> Result<()> {
    writeln!(
        out,
        "\n| process | VmRSS at {warm_up_minutes:.0} min / end (MB) | growth | RssAnon at {warm_up_minutes:.0} min / end (MB) | growth | restarts |\n|---|---|---|---|---|---|"
    )?;
    let mb = |kb: u64| kb as f64 / 1_024.0;
    for (name, s) in series {
        match (
            s.growth(warm_up_minutes, false),
            s.growth(warm_up_minutes, true),
        ) {
            (Some((r0, r1, rg)), Some((a0, a1, ag))) => writeln!(
                out,
                "| {name} | {:.1} / {:.1} | {rg:+.2} % | {:.1} / {:.1} | {ag:+.2} % | {} |",
                mb(r0),
                mb(r1),
                mb(a0),
                mb(a1),
                s.restarts
            )?,
            _ => writeln!(out, "| {name} | (not sampled after the warm-up) | | | | |")?,
        }
    }
    Ok(())
}
