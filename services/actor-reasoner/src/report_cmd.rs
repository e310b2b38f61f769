//! `actor-reasoner report`: the paper's tables and figures from the runs of `eval --results`.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// The results directory `eval --results` wrote into.
    #[arg(long)]
    pub results: PathBuf,
    /// The markdown report (default: DIR/RESULTS.md); plots go into a folder beside it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Markdown appended verbatim under "Reading the numbers" (the explanations of the gaps).
    #[arg(long)]
    pub notes: Option<PathBuf>,
}

pub fn run(args: ReportArgs) -> Result<()> {
    let written =
        evaluation::report::write(&args.results, args.out.as_deref(), args.notes.as_deref())?;
    println!(
        "report: {} ({} runs; plots in {})",
        written.report.display(),
        written.runs,
        written.plots.display()
    );
    Ok(())
}
