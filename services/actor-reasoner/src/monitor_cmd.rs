//! `actor-reasoner monitor`: the live terminal view of a vehicle, over zenoh only.

use anyhow::{Context, Result, bail};
use clap::Args;
use launcher::supervisor::{install_stop_handler, stop_requested};
use monitor::VehicleSubscription;
use monitor::state::Staleness;
use monitor::view;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct MonitorArgs {
    /// The bridge, `replay` or router to connect to [default without --zenoh-config:
    /// tcp/127.0.0.1:7447].
    #[arg(long)]
    pub connect: Option<String>,
    /// The vehicle to watch (its `[ipc] vehicle`).
    #[arg(long, default_value = "av1")]
    pub vehicle: String,
    /// A zenoh configuration file (router, TLS, credentials): see deploy/zenoh/.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Streams (scene, command, actuation) are marked stale after this long without a message.
    #[arg(long, default_value_t = 1000)]
    pub stale_after_ms: u64,
    /// Instead of the live screen: watch this many seconds, print the screen once as text and
    /// exit (for scripts and logs; needs no terminal).
    #[arg(long)]
    pub snapshot_after: Option<f64>,
    /// Width and height of the snapshot, in cells.
    #[arg(long, default_value = "120x40", value_parser = parse_size)]
    pub snapshot_size: (u16, u16),
}

fn parse_size(text: &str) -> Result<(u16, u16), String> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, got {text:?}"))?;
    let parse = |s: &str| {
        s.parse::<u16>()
            .ok()
            .filter(|n| (20..=1000).contains(n))
            .ok_or_else(|| format!("{s:?} is not a size between 20 and 1000 cells"))
    };
    Ok((parse(w)?, parse(h)?))
}

pub fn run(args: MonitorArgs) -> Result<()> {
    if args.stale_after_ms == 0 {
        bail!("--stale-after-ms must be positive");
    }
    let staleness = Staleness {
        stream_after: Duration::from_millis(args.stale_after_ms),
    };
    let config =
        monitor::subscription_config(args.connect.as_deref(), args.zenoh_config.as_deref())?;
    let source = match (&args.connect, &args.zenoh_config) {
        (Some(c), _) => c.clone(),
        (None, Some(file)) => file.display().to_string(),
        (None, None) => "tcp/127.0.0.1:7447".to_string(),
    };
    let mut observer = VehicleSubscription::open(config, &args.vehicle)?;
    install_stop_handler();
    if let Some(seconds) = args.snapshot_after {
        if !(seconds.is_finite() && seconds >= 0.0) {
            bail!("--snapshot-after must be a number of seconds, got {seconds}");
        }
        let until = Instant::now() + Duration::from_secs_f64(seconds);
        while Instant::now() < until && !stop_requested() {
            observer.pump(Duration::from_millis(50))?;
        }
        let (width, height) = args.snapshot_size;
        print!(
            "{}",
            view::snapshot_text(
                &observer.view,
                &staleness,
                &source,
                Instant::now(),
                width,
                height
            )?
        );
        return Ok(());
    }
    if !std::io::stdout().is_terminal() {
        bail!("the live monitor needs a terminal; use --snapshot-after SECONDS for text output");
    }
    let mut terminal = ratatui::try_init().context("setting up the terminal")?;
    let result = live(&mut terminal, &mut observer, &staleness, &source);
    ratatui::restore();
    result
}

fn live(
    terminal: &mut ratatui::DefaultTerminal,
    observer: &mut VehicleSubscription,
    staleness: &Staleness,
    source: &str,
) -> Result<()> {
    const FRAME: Duration = Duration::from_millis(100);
    loop {
        observer.pump(FRAME)?;
        let now = Instant::now();
        terminal.draw(|frame| view::draw(frame, &observer.view, staleness, source, now))?;
        while event::poll(Duration::ZERO)? {
            if let Event::Key(key) = event::read()?
                && key.kind == KeyEventKind::Press
            {
                let ctrl_c =
                    key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL);
                if ctrl_c || matches!(key.code, KeyCode::Char('q') | KeyCode::Esc) {
                    return Ok(());
                }
            }
        }
        if stop_requested() {
            return Ok(());
        }
    }
}
