//! `actor-reasoner intent`: train and evaluate the instruction intent model.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use embedder::Embedder;
use intent::{IntentModel, IntentTraining, LabelledPhrase, parse_corpus};
use ipc_schema::{CorpusSplit, HumanPopulation};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Subcommand, Debug)]
pub enum IntentCommand {
    /// Train on the corpus's training split and save the model.
    Train(IntentTrainArgs),
    /// Accuracy on the held-out split, against the keyword-free baseline of matching the
    /// nearest of the reference's ten sentences.
    Eval(IntentEvalArgs),
}

#[derive(Args, Debug)]
pub struct CorpusArgs {
    /// Labelled phrases (default: the shipped data/instructions/phrases.tsv).
    #[arg(long)]
    pub corpus: Option<PathBuf>,
    /// Seed of the training (the model is deterministic for a seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// L2 penalty (default: the shipped setting).
    #[arg(long)]
    pub l2: Option<f64>,
    /// Training epochs (default: the shipped setting).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Scale of the word n-gram features (0: the embedding alone).
    #[arg(long)]
    pub ngram_weight: Option<f64>,
    /// Scale of the role features: whose going or waiting the words name (0: none).
    #[arg(long)]
    pub role_weight: Option<f64>,
}

impl CorpusArgs {
    fn training(&self) -> IntentTraining {
        let d = IntentTraining::default();
        IntentTraining {
            seed: self.seed,
            l2: self.l2.unwrap_or(d.l2),
            epochs: self.epochs.unwrap_or(d.epochs),
            ngram_weight: self.ngram_weight.unwrap_or(d.ngram_weight),
            role_weight: self.role_weight.unwrap_or(d.role_weight),
            ..d
        }
    }
}

#[derive(Args, Debug)]
pub struct IntentTrainArgs {
    #[command(flatten)]
    pub corpus: CorpusArgs,
    /// Where the trained model goes (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the training phrases that cross-validation reads wrong (the held-out split is
    /// never looked at here).
    #[arg(long)]
    pub verbose: bool,
}

#[derive(Args, Debug)]
pub struct IntentEvalArgs {
    #[command(flatten)]
    pub corpus: CorpusArgs,
    /// A saved model (default: train one now from the corpus).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print every held-out phrase with its reading.
    #[arg(long)]
    pub verbose: bool,
}

fn corpus(args: &CorpusArgs) -> Result<Vec<LabelledPhrase>> {
    Ok(match &args.corpus {
        Some(path) => phrase_corpus::load(&path.to_string_lossy())?,
        None => parse_corpus(intent::DEFAULT_CORPUS)?,
    })
}

pub fn embedder() -> Result<Embedder> {
    let dir = model_fetch::default_cache_dir().join(model_fetch::MINILM_DIR);
    Embedder::load(&dir).with_context(|| format!("loading the embedder from {}", dir.display()))
}

pub fn run(command: IntentCommand) -> Result<()> {
    match command {
        IntentCommand::Train(args) => {
            let phrases = corpus(&args.corpus)?;
            let embedder = embedder()?;
            let training = args.corpus.training();
            let t = Instant::now();
            let model = IntentModel::train(&embedder, &phrases, &training)?;
            crate::prepare_output(&args.out)?;
            model.save(&args.out)?;
            if args.verbose {
                let train = phrases.iter().filter(|p| !p.held_out);
                for (phrase, answer) in train.zip(&model.cross_validated_answers) {
                    if phrase.intent != *answer {
                        let roles = intent::roles(&phrase.text);
                        println!(
                            "{:<8} read {:<8} sign {:+.0} {}",
                            phrase.intent.as_str(),
                            answer.as_str(),
                            roles.speaker_first_sign(),
                            phrase.text
                        );
                    }
                }
            }
            println!(
                "trained on {} phrases in {:.1} s (temperature {:.2}, threshold {:.2}; cross-validated on the training split: {:.1}% right, {} rush<->yield reversed); saved {}",
                model.trained_on,
                t.elapsed().as_secs_f64(),
                model.temperature,
                model.threshold,
                100.0 * model.cross_validated_accuracy,
                model.cross_validated_reversals,
                args.out.display()
            );
            Ok(())
        }
        IntentCommand::Eval(args) => eval(args),
    }
}

fn eval(args: IntentEvalArgs) -> Result<()> {
    let phrases = corpus(&args.corpus)?;
    let embedder = embedder()?;
    let t = Instant::now();
    let model = match &args.model {
        Some(path) => IntentModel::load(path, embedder.dim())?,
        None => IntentModel::train(&embedder, &phrases, &args.corpus.training())?,
    };
    let train_s = t.elapsed().as_secs_f64();
    Ok(evaluation::intent_eval::evaluate(
        &model,
        &embedder,
        &phrases,
        train_s,
        args.verbose,
        &mut std::io::stdout(),
    )?)
}

/// Who the simulated humans are and what they say.
#[derive(Args, Debug, Clone)]
pub struct HumanArgs {
    /// The human population: `reference` (the reference's humans, for reproducing the paper)
    /// or `mixed` (each human drawn from overlapping per-style distributions, boundedly
    /// rational, speaking early or never; see docs/SIMULATION.md).
    #[arg(long, default_value_t = HumanPopulation::default())]
    pub humans: HumanPopulation,
    /// Draw the humans' phrasings from this corpus TSV (`default`: the shipped
    /// data/instructions/phrases.tsv) instead of the reference's ten sentences; `mixed`
    /// humans speak the shipped corpus unless told otherwise.
    #[arg(long)]
    pub phrases: Option<String>,
    /// Which split's phrasings to speak: train, heldout or all (training uses train,
    /// evaluation heldout, by default).
    #[arg(long)]
    pub phrases_split: Option<CorpusSplit>,
}

impl HumanArgs {
    /// The corpus the humans speak from, if any.
    fn corpus(&self) -> Option<&str> {
        phrase_corpus::spoken_by(self.humans, self.phrases.as_deref())
    }

    /// What the humans speak, for a report.
    pub fn describe(&self, default_split: CorpusSplit) -> String {
        phrase_corpus::describe(self.corpus(), self.phrases_split.unwrap_or(default_split))
    }

    /// The phrase book, `default_split` applying when none was given.
    pub fn book(&self, default_split: CorpusSplit) -> Result<Option<sim::speech::PhraseBook>> {
        let split = self.phrases_split.unwrap_or(default_split);
        Ok(match self.corpus() {
            None => None,
            Some(source) => Some(sim::speech::PhraseBook::from_corpus(source, split)?),
        })
    }
}

#[derive(Args, Debug)]
pub struct UnderstandArgs {
    /// What the human said.
    pub text: String,
    /// A saved intent model (default: trained now from the shipped corpus).
    #[arg(long)]
    pub intent_model: Option<PathBuf>,
}

pub fn understand(args: UnderstandArgs) -> Result<()> {
    let understanding = reasoner::loader::load_understanding(args.intent_model.as_deref())?;
    // First call warms the embedder; the second is the one timed.
    understanding
        .model
        .read(&understanding.embedder, &args.text)?;
    let t = Instant::now();
    let reading = understanding
        .model
        .read(&understanding.embedder, &args.text)?;
    let elapsed_ms = t.elapsed().as_secs_f64() * 1e3;
    let [rush, yield_, unclear] = reading.probabilities;
    println!(
        "{:?}: {} (confidence {:.2}; rush {rush:.2}, yield {yield_:.2}, unclear {unclear:.2}) in {elapsed_ms:.1} ms (embedding + classification)",
        args.text,
        reading.intent.as_str(),
        reading.confidence
    );
    Ok(())
}
