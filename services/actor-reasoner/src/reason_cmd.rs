//! `actor-reasoner reason`: one verdict (or one per labelled scene) from a scene file.

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use ipc_schema::SceneFrame;
use ipc_schema::mirror::SceneFrameJson;
use models::intent::IntentModel;
use models::llm::{Llm, WeightFormat};
use models::reasoner::cases::SceneCase;
use models::reasoner::{Reasoner, ReasonerConfig, ReasonerMode, Understanding, Verdict};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum ModeArg {
    Training,
    Deployment,
}

impl From<ModeArg> for ReasonerMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Training => ReasonerMode::Training,
            ModeArg::Deployment => ReasonerMode::Deployment,
        }
    }
}

/// What every command that runs a Reasoner takes.
#[derive(Args, Debug, Clone)]
pub struct ReasonerArgs {
    /// A llama-family GGUF (default: the fetched SmolLM2-135M-Instruct).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = ModeArg::Deployment)]
    pub mode: ModeArg,
    /// Weight of the LLM's own answers against the observer and the words (default: 0 for
    /// models under 1B weights, 1 above).
    #[arg(long)]
    pub llm_weight: Option<f64>,
    /// A trained intent model (`intent train`); default: trained at start-up from the shipped
    /// corpus (a few seconds).
    #[arg(long)]
    pub intent_model: Option<PathBuf>,
    /// The format the weights run in; `auto` times Q8_0 and f32 at start-up (a few seconds)
    /// and keeps the faster on this CPU.
    #[arg(long, value_enum, default_value_t = WeightsArg::Auto)]
    pub weights: WeightsArg,
}

impl ReasonerArgs {
    /// The defaults of the command line: the default model in deployment mode.
    pub fn deployment_defaults() -> Self {
        Self {
            model: None,
            mode: ModeArg::Deployment,
            llm_weight: None,
            intent_model: None,
            weights: WeightsArg::Auto,
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum WeightsArg {
    /// Whichever of Q8_0 and f32 is faster here, measured at start-up.
    Auto,
    /// As the file stores them (Q4_1 for the default model: candle's slow scalar path).
    AsShipped,
    #[value(name = "q8_0")]
    Q8_0,
    F32,
}

impl WeightsArg {
    /// The fixed format, or `None` for `auto`.
    pub fn format(self) -> Option<WeightFormat> {
        match self {
            WeightsArg::Auto => None,
            WeightsArg::AsShipped => Some(WeightFormat::AsShipped),
            WeightsArg::Q8_0 => Some(WeightFormat::Q8_0),
            WeightsArg::F32 => Some(WeightFormat::F32),
        }
    }
}

pub fn default_model_path() -> PathBuf {
    models::fetch::default_cache_dir().join(models::fetch::SMOLLM2_GGUF.name)
}

/// The embedder and intent model, loaded or trained from the shipped corpus.
pub fn load_understanding(intent_model: Option<&Path>) -> Result<Understanding> {
    let dir = models::fetch::default_cache_dir();
    let model = match intent_model {
        Some(path) => Some(IntentModel::load(path, models::embedder::EMBEDDING_DIM)?),
        None => None,
    };
    Understanding::load_default(&dir, model).with_context(|| {
        format!(
            "loading the embedder and intent model from {}",
            dir.display()
        )
    })
}

/// A Reasoner as `args` say; `format` `None` picks the faster weights on this CPU.
pub fn load_reasoner(
    args: &ReasonerArgs,
    format: Option<WeightFormat>,
    reuse_prefix: bool,
) -> Result<Reasoner> {
    let understanding = load_understanding(args.intent_model.as_deref())?;
    let speedups = Speedups {
        reuse_prefix,
        draft_messages: reuse_prefix,
    };
    load_reasoner_with(args, format, speedups, understanding.model)
}

/// The two speed-ups `bench reasoner` measures against the naive path (both on by default).
#[derive(Clone, Copy, Debug)]
pub struct Speedups {
    /// Continue from the cached prompt prefix.
    pub reuse_prefix: bool,
    /// Check earlier messages as drafts.
    pub draft_messages: bool,
}

/// [`load_reasoner`] with an intent model already at hand.
pub fn load_reasoner_with(
    args: &ReasonerArgs,
    format: Option<WeightFormat>,
    speedups: Speedups,
    intent_model: IntentModel,
) -> Result<Reasoner> {
    let path = args.model.clone().unwrap_or_else(default_model_path);
    let llm = match format {
        Some(format) => Llm::load_with(&path, format)?,
        None => {
            let (llm, timings) = Llm::load_fastest(&path)?;
            tracing::info!(
                "weights: {:?} chosen on this CPU ({})",
                llm.format(),
                timings
                    .iter()
                    .map(|(f, s)| format!("{f:?} {:.0} ms", s * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            llm
        }
    };
    let understanding =
        Understanding::load_default(&models::fetch::default_cache_dir(), Some(intent_model))?;
    let config = ReasonerConfig {
        mode: args.mode.into(),
        llm_weight: args.llm_weight,
        reuse_prefix: speedups.reuse_prefix,
        draft_messages: speedups.draft_messages,
        ..ReasonerConfig::default()
    };
    if let Some(w) = args.llm_weight
        && !(w.is_finite() && w >= 0.0)
    {
        bail!("--llm-weight must be a finite number >= 0, got {w}");
    }
    Ok(Reasoner::new(
        llm,
        Some(understanding),
        config,
        models::ObserverConfig::default(),
    )?)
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
    Ok(models::reasoner::cases::parse_cases(&text)?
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
    let mut reasoner = load_reasoner(&args.reasoner, args.reasoner.weights.format(), true)?;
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
