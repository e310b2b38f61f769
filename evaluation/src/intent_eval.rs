//! `intent eval`: the instruction intent model on the corpus's held-out split, beside the
//! nearest of the reference's sentences, with its calibration and its cost.

use crate::error::Result;
use intent::{InstructionIntent, IntentModel, IntentScore, LabelledPhrase};
use std::io::Write;
use std::time::Instant;

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64) * (*y as f64))
        .sum()
}

/// Scores `model` on the held-out phrases of `phrases` and writes the table to `out`;
/// `train_s` is how long the model took to train (0 for a loaded one); `verbose` lists every
/// phrase with its reading.
pub fn evaluate(
    model: &IntentModel,
    embedder: &embedder::Embedder,
    phrases: &[LabelledPhrase],
    train_s: f64,
    verbose: bool,
    out: &mut dyn Write,
) -> Result<()> {
    let held: Vec<&LabelledPhrase> = phrases.iter().filter(|p| p.held_out).collect();
    let texts: Vec<&str> = held.iter().map(|p| p.text.as_str()).collect();
    let t = Instant::now();
    let embeddings = embedder.embed(&texts)?;
    let embed_ms = t.elapsed().as_secs_f64() * 1e3 / held.len().max(1) as f64;
    let (reference, reference_embeddings) = reference_sentences(embedder)?;
    let mut ours = IntentScore::default();
    let mut nearest = IntentScore::default();
    let mut calibration = [(0usize, 0usize, 0.0f64); 5];
    let t = Instant::now();
    let readings: Vec<_> = embeddings
        .iter()
        .zip(&texts)
        .map(|(e, t)| model.read_embedded(e, t))
        .collect();
    let classify_us = t.elapsed().as_secs_f64() * 1e6 / held.len().max(1) as f64;
    for ((phrase, embedding), reading) in held.iter().zip(&embeddings).zip(&readings) {
        ours.add(phrase.intent, reading.intent);
        let best = reference_embeddings
            .iter()
            .enumerate()
            .max_by(|a, b| cosine(embedding, a.1).total_cmp(&cosine(embedding, b.1)))
            .map_or(InstructionIntent::Unclear, |(k, _)| reference[k].1);
        nearest.add(phrase.intent, best);
        // Reliability of the top-class probability (before the threshold).
        let (k, p) = reading
            .probabilities
            .iter()
            .enumerate()
            .fold((0, 0.0), |b, (k, &p)| if p > b.1 { (k, p) } else { b });
        let bin = ((p * 5.0) as usize).min(4);
        calibration[bin].0 += 1;
        calibration[bin].1 += usize::from(InstructionIntent::ALL[k] == phrase.intent);
        calibration[bin].2 += p;
        if verbose {
            writeln!(
                out,
                "{:<8} {:<8} {:.2} {}",
                phrase.intent.as_str(),
                reading.intent.as_str(),
                reading.confidence,
                phrase.text
            )?;
        }
    }
    let ece: f64 = calibration
        .iter()
        .filter(|b| b.0 > 0)
        .map(|b| (b.1 as f64 - b.2).abs())
        .sum::<f64>()
        / held.len().max(1) as f64;
    let scores = HeldOutScores {
        held_out: held.len(),
        training_split: phrases.len() - held.len(),
        train_s,
        ours,
        nearest,
        ece,
        embed_ms,
        classify_us,
    };
    write_summary(out, model, &scores)
}

/// What `evaluate` measured on the held-out split.
struct HeldOutScores {
    held_out: usize,
    training_split: usize,
    train_s: f64,
    ours: IntentScore,
    nearest: IntentScore,
    /// Expected calibration error of the top-class probability.
    ece: f64,
    embed_ms: f64,
    classify_us: f64,
}

/// The reference's sentences with the intent each was spoken for.
type LabelledSentences = Vec<(&'static str, InstructionIntent)>;

/// The baseline's sentences: the reference's ten (rush or yield, never unclear), embedded.
fn reference_sentences(
    embedder: &embedder::Embedder,
) -> Result<(LabelledSentences, Vec<Vec<f32>>)> {
    let reference: Vec<(&str, InstructionIntent)> = sim::speech::REFERENCE_RUSH_PHRASES
        .iter()
        .map(|s| (*s, InstructionIntent::Rush))
        .chain(
            sim::speech::REFERENCE_YIELD_PHRASES
                .iter()
                .map(|s| (*s, InstructionIntent::Yield)),
        )
        .collect();
    let embeddings = embedder.embed(&reference.iter().map(|(s, _)| *s).collect::<Vec<_>>())?;
    Ok((reference, embeddings))
}

fn write_summary(out: &mut dyn Write, model: &IntentModel, scores: &HeldOutScores) -> Result<()> {
    let HeldOutScores {
        held_out,
        training_split,
        train_s,
        ours,
        nearest,
        ece,
        embed_ms,
        classify_us,
    } = scores;
    writeln!(
        out,
        "held-out phrases: {} (training split {}, cross-validated accuracy there {:.1}%, {} reversed); model trained in {train_s:.1} s, temperature {:.2}, threshold {:.2}",
        held_out,
        training_split,
        100.0 * model.cross_validated_accuracy,
        model.cross_validated_reversals,
        model.temperature,
        model.threshold
    )?;
    writeln!(
        out,
        "| reader | accuracy | rush<->yield reversed | answered unclear |"
    )?;
    writeln!(out, "|---|---|---|---|")?;
    for (name, s) in [
        ("intent model (MiniLM + calibrated linear)", ours),
        ("nearest reference sentence (MiniLM cosine)", nearest),
    ] {
        let unclear: usize = (0..3).map(|t| s.confusion[t][2]).sum();
        writeln!(
            out,
            "| {name} | {}/{} ({:.1}%) | {} | {} |",
            s.correct,
            s.total,
            100.0 * s.accuracy(),
            s.reversed,
            unclear
        )?;
    }
    writeln!(
        out,
        "\nconfusion of the intent model (rows truth, columns answer: rush, yield, unclear):"
    )?;
    for (t, row) in ours.confusion.iter().enumerate() {
        writeln!(out, "  {:<8} {:?}", InstructionIntent::ALL[t].as_str(), row)?;
    }
    writeln!(
        out,
        "expected calibration error of the top-class probability: {ece:.3}"
    )?;
    writeln!(
        out,
        "cost per instruction: embedding {embed_ms:.1} ms (batched over the held-out set), classification {classify_us:.1} us"
    )?;
    Ok(())
}
