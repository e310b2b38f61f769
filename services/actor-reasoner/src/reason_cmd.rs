//! `actor-reasoner reason`: one verdict (or one per labelled scene) from a scene file.

use anyhow::{Context, Result, bail};
use clap::Args;
use ipc_schema::SceneFrame;
use ipc_schema::WeightChoice;
use ipc_schema::mirror::SceneFrameJson;
use reasoner::cases::SceneCase;
use reasoner::loader::ReasonerSpec;
use reasoner::{ReasonerMode, Verdict};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// What every command that runs a Reasoner takes.
#[derive(Args, Debug, Clone)]
pub struct ReasonerArgs {
    /// A llama-family GGUF (default: the fetched SmolLM2-135M-Instruct).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// `deployment` (answer the fields only, fastest) or `training` (also a reasoning line,
    /// stored in memories).
    #[arg(long, default_value_t = ReasonerMode::Deployment)]
    pub mode: ReasonerMode,
    /// Weight of the LLM's own answers against the observer and the words (default: 0 for
    /// models under 1B weights, 1 above).
    #[arg(long)]
    pub llm_weight: Option<f64>,
    /// A trained intent model (`intent train`); default: trained at start-up from the shipped
    /// corpus (a few seconds).
    #[arg(long)]
    pub intent_model: Option<PathBuf>,
    /// The format the weights run in: auto, as-shipped, q8_0 or f32; `auto` times Q8_0 and
    /// f32 at start-up (a few seconds) and keeps the faster on this CPU.
    #[arg(long, default_value_t = WeightChoice::default())]
    pub weights: WeightChoice,
}

impl ReasonerArgs {
    /// The Reasoner these flags describe, every speed-up on.
    pub fn spec(&self) -> ReasonerSpec {
        ReasonerSpec {
            model: self.model.clone(),
            mode: self.mode,
            llm_weight: self.llm_weight,
            intent_model: self.intent_model.clone(),
            weights: self.weights,
            ..ReasonerSpec::deployment()
        }
    }
}

#[derive(Args, Debug)]
pub struct ReasonArgs {
    /// A scene frame (JSON mirror), a list of frames oldest first, or scene cases (the format
    /// of data/reasoner/labelled_scenes.json).
    #[arg(long)]
    pub scene: PathBuf,
    /// The human's latest words (overrides a case's own).
    #[arg(long)]
    pub instruction: Option<String>,
    /// The human to reason about (default: the opponent of highest risk).
    #[arg(long)]
    pub hv: Option<u32>,
    /// Only this case of a case file.
    #[arg(long)]
    pub case: Option<String>,
    /// Print verdicts as JSON lines.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub reasoner: ReasonerArgs,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum SceneInput {
    Cases(Vec<SceneCase>),
    Case(Box<SceneCase>),
    Frames(Vec<SceneFrameJson>),
    Frame(Box<SceneFrameJson>),
}

/// (id, frames oldest first, instruction, case) for each scene in the file.
type Stream = (String, Vec<SceneFrame>, Option<String>, Option<SceneCase>);

fn read_streams(path: &Path) -> Result<Vec<Stream>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let input: SceneInput = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: neither a scene frame, a list of frames nor scene cases",
            path.display()
        )
    })?;
    let frames = |list: Vec<SceneFrameJson>| -> Result<Vec<SceneFrame>> {
        list.iter()
            .map(|f| SceneFrame::try_from(f).map_err(anyhow::Error::from))
            .collect()
    };
    Ok(match input {
        SceneInput::Frame(f) => vec![("scene".into(), frames(vec![*f])?, None, None)],
        SceneInput::Frames(list) => vec![("scene".into(), frames(list)?, None, None)],
        SceneInput::Case(c) => checked_cases(vec![*c])?,
        SceneInput::Cases(cases) => checked_cases(cases)?,
    })
}

/// Cases through the checked parser, so that bad values are named.
fn checked_cases(cases: Vec<SceneCase>) -> Result<Vec<Stream>> {
    let text = serde_json::to_string(&cases)?;
    Ok(reasoner::cases::parse_cases(&text)?
        .into_iter()
        .map(|c| (c.id.clone(), c.frames(), c.instruction.clone(), Some(c)))
        .collect())
}

/// Agreement of one source with the labels: (intent agreed, style agreed, action agreed).
#[derive(Default)]
struct Agreement {
    cases: usize,
    intent: [usize; 4],
    style: [usize; 4],
    action: [usize; 2],
}

pub fn run(args: ReasonArgs) -> Result<()> {
    let mut streams = read_streams(&args.scene)?;
    if let Some(id) = &args.case {
        streams.retain(|s| &s.0 == id);
        if streams.is_empty() {
            bail!("no case {id:?} in {}", args.scene.display());
        }
    }
    let mut reasoner = reasoner::loader::load_reasoner(&args.reasoner.spec())?;
    if !args.json {
        println!(
            "Reasoner: {} ({:?} mode, {}-token cached prefix; ms are prompt/prefill/decode, tokens fed/decoded)",
            reasoner.model_tag(),
            reasoner.config().mode,
            reasoner.prefix_tokens()
        );
        println!(
            "| scene | said | intent (source) | style (source) | action | eHMI | LLM intent/style/action | label | ms (prompt/prefill/decode) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
    }
    let mut agreement = Agreement::default();
    for (id, frames, case_instruction, case) in streams {
        reasoner.reset();
        let Some((last, history)) = frames.split_last() else {
            bail!("{id}: no frames");
        };
        for f in history {
            reasoner.observe(f)?;
        }
        let instruction = args.instruction.clone().or(case_instruction);
        let verdict = reasoner.reason_on(last, args.hv, instruction.as_deref(), None)?;
        if let Some(label) = case.as_ref().and_then(|c| c.label.as_ref()) {
            agreement.cases += 1;
            let llm = verdict.llm.as_ref();
            let motion = verdict.evidence.motion.as_ref();
            let words = verdict.instruction_reading.map(|r| r.intent.to_hv_intent());
            let hits_intent = [
                verdict.intent == label.intent,
                llm.is_some_and(|l| l.intent == label.intent),
                motion.is_some_and(|m| m.intent == label.intent),
                words == Some(label.intent),
            ];
            let hits_style = [
                verdict.style == label.style,
                llm.is_some_and(|l| l.style == label.style),
                motion.is_some_and(|m| m.style == label.style),
                false,
            ];
            for k in 0..4 {
                agreement.intent[k] += usize::from(hits_intent[k]);
                agreement.style[k] += usize::from(hits_style[k]);
            }
            agreement.action[0] += usize::from(verdict.action == label.action);
            agreement.action[1] += usize::from(llm.is_some_and(|l| l.action == label.action));
        }
        if args.json {
            println!("{}", serde_json::to_string(&verdict)?);
        } else {
            print_row(&id, instruction.as_deref(), &verdict, case.as_ref());
        }
    }
    if agreement.cases > 0 && !args.json {
        let n = agreement.cases;
        let pct = |k: usize| format!("{k}/{n} ({:.0}%)", 100.0 * k as f64 / n as f64);
        println!("\nAgreement with the hand labels over {n} scenes:");
        println!("| source | intent | style | action |");
        println!("|---|---|---|---|");
        println!(
            "| verdict (fused) | {} | {} | {} |",
            pct(agreement.intent[0]),
            pct(agreement.style[0]),
            pct(agreement.action[0])
        );
        println!(
            "| LLM alone | {} | {} | {} |",
            pct(agreement.intent[1]),
            pct(agreement.style[1]),
            pct(agreement.action[1])
        );
        println!(
            "| observer alone (motion) | {} | {} | - |",
            pct(agreement.intent[2]),
            pct(agreement.style[2])
        );
        println!(
            "| instruction model alone (words) | {} | - | - |",
            pct(agreement.intent[3])
        );
    }
    Ok(())
}

fn print_row(id: &str, said: Option<&str>, v: &Verdict, case: Option<&SceneCase>) {
    let llm = v
        .llm
        .as_ref()
        .map(|l| format!("{}/{}/{}", l.intent, l.style, l.action))
        .unwrap_or_else(|| "-".into());
    let label = case
        .and_then(|c| c.label.as_ref())
        .map(|l| format!("{}/{}/{}", l.intent, l.style, l.action))
        .unwrap_or_else(|| "-".into());
    let ehmi = if v.is_fallback() {
        format!("{} (fallback)", v.ehmi)
    } else {
        v.ehmi.clone()
    };
    println!(
        "| {id} | {} | {} ({:?}) | {} ({:?}) | {} | {} | {llm} | {label} | {:.0}/{:.0}/{:.0} ({}/{}) |",
        said.unwrap_or("-"),
        v.intent,
        v.intent_source,
        v.style,
        v.style_source,
        v.action,
        ehmi,
        v.latency.prompt_ns as f64 / 1e6,
        v.latency.prefill_ns as f64 / 1e6,
        v.latency.decode_ns as f64 / 1e6,
        v.latency.prompt_tokens,
        v.latency.decoded_tokens,
    );
}
