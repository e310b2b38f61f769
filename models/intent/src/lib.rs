//! What a human driver's words mean for the conflict: rush (the human goes first), yield (the
//! human lets the AV go first) or unclear, from a multinomial logistic regression on MiniLM
//! sentence embeddings trained on a labelled phrase corpus.
//!
//! Why a trained component: on natural paraphrases the 135M LLM answers at chance and the
//! nearest of the reference's ten sentences by cosine gets 8/20, while a linear model on the
//! embeddings generalises (measured in docs/INSTRUCTIONS.md). The confidence is
//! calibrated by temperature scaling on cross-validated predictions of the training split, so
//! nothing is tuned on the held-out split.

mod heard;
mod roles;
mod spelling;

pub(crate) use spelling::words;
mod understanding;

pub use heard::{HeardWords, MAX_SPEAKERS};
pub use phrase_corpus::{
    CorpusError, DEFAULT_CORPUS, InstructionIntent, LabelledPhrase, SHIPPED_CORPUS, parse_corpus,
};
pub use understanding::Understanding;

pub use roles::{ROLE_FEATURES, Roles, roles};

use embedder::{Embedder, EmbedderError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The understood intent of one instruction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstructionReading {
    /// `Unclear` when the model says so or is less sure than its threshold.
    pub intent: InstructionIntent,
    /// Probability of `intent` (for `Unclear` below threshold: of the most likely class).
    pub confidence: f64,
    /// Calibrated probabilities in [`InstructionIntent::ALL`] order.
    pub probabilities: [f64; 3],
}

impl InstructionReading {
    /// Probability that the human goes first, given only the words (None when unclear).
    pub fn rush_probability(&self) -> Option<f64> {
        let [rush, yield_, _] = self.probabilities;
        (self.intent != InstructionIntent::Unclear).then(|| rush / (rush + yield_).max(1e-12))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum IntentError {
    #[error(transparent)]
    Corpus(#[from] CorpusError),
    #[error("corpus has no {0} phrase in its training split")]
    MissingClass(&'static str),
    #[error("intent model {path}: {detail}")]
    ModelFile { path: String, detail: String },
    #[error("embedder: {0}")]
    Embedder(#[from] EmbedderError),
}

/// How many correct answers one reversed answer (rush read as yield, or yield as rush) costs
/// when the threshold is chosen.
pub const REVERSAL_COST: f64 = 2.0;

/// Training settings; the defaults are what `intent train` uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntentTraining {
    pub l2: f64,
    pub learning_rate: f64,
    pub epochs: usize,
    /// Folds for the cross-validated temperature fit.
    pub folds: usize,
    /// Below this probability the answer is `Unclear`; 0 chooses it by cross-validation.
    pub threshold: f64,
    pub seed: u64,
    /// Hashed word unigram and bigram counts appended to the embedding, and their scale
    /// (0: the embedding alone). Mean-pooled sentence embeddings barely tell "I go first"
    /// from "you go first"; the learnt word pairs do.
    pub ngram_buckets: usize,
    pub ngram_weight: f64,
    /// Scale of the role features ([`roles`]: whose going or waiting the words name; 0: none).
    /// Absent from model files written before it existed, which had none.
    #[serde(default)]
    pub role_weight: f64,
}

impl IntentTraining {
    /// Feature dimensions beyond the embedding.
    pub fn extra_dims(&self) -> usize {
        self.ngram_buckets
            + if self.role_weight != 0.0 {
                ROLE_FEATURES
            } else {
                0
            }
    }
}

impl Default for IntentTraining {
    fn default() -> Self {
        Self {
            l2: 1e-4,
            learning_rate: 2.0,
            epochs: 1500,
            folds: 5,
            threshold: 0.0,
            seed: 1,
            ngram_buckets: 1024,
            ngram_weight: 1.0,
            role_weight: 1.0,
        }
    }
}

/// A trained intent model: weights over the embedding, a temperature, a threshold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntentModel {
    /// Embedding dimensions (the feature vector adds the n-gram buckets).
    pub embedding_dim: usize,
    /// `[class][dim]`, bias last.
    pub weights: Vec<Vec<f64>>,
    pub temperature: f64,
    pub threshold: f64,
    pub training: IntentTraining,
    pub trained_on: usize,
    /// Accuracy of the cross-validated, thresholded answers on the training split (what the
    /// settings are chosen by; the held-out split is never looked at).
    pub cross_validated_accuracy: f64,
    /// Rush read as yield or yield as rush among those cross-validated answers.
    #[serde(default)]
    pub cross_validated_reversals: usize,
    /// Those answers, in the order of the training phrases (kept in memory only: for
    /// reading the training split's misses, never the held-out split's).
    #[serde(skip)]
    pub cross_validated_answers: Vec<InstructionIntent>,
}

fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The feature vector as its non-zero entries `(index, value)`: the embedding, then
/// L2-normalised hashed word unigram, bigram and trigram counts scaled by `ngram_weight`
/// (sparse, hence the form), then the role features scaled by `role_weight`.
pub fn features(embedding: &[f32], text: &str, training: &IntentTraining) -> Vec<(u32, f32)> {
    let mut out: Vec<(u32, f32)> = embedding
        .iter()
        .enumerate()
        .map(|(i, v)| (i as u32, *v))
        .collect();
    let role_base = (embedding.len() + training.ngram_buckets) as u32;
    if training.role_weight != 0.0 {
        let weight = training.role_weight as f32;
        out.extend(
            roles(text)
                .values()
                .iter()
                .enumerate()
                .filter(|(_, v)| **v != 0.0)
                .map(|(k, v)| (role_base + k as u32, v * weight)),
        );
    }
    let (buckets, weight) = (training.ngram_buckets, training.ngram_weight);
    if buckets == 0 || weight == 0.0 {
        return out;
    }
    let mut counts: Vec<(usize, f32)> = Vec::new();
    let w = words(text);
    let mut add = |g: &str| {
        let b = (fnv1a(g) % buckets as u64) as usize;
        match counts.iter_mut().find(|(k, _)| *k == b) {
            Some((_, c)) => *c += 1.0,
            None => counts.push((b, 1.0)),
        }
    };
    for (i, word) in w.iter().enumerate() {
        add(word);
        if let Some(next) = w.get(i + 1) {
            add(&format!("{word} {next}"));
            if let Some(third) = w.get(i + 2) {
                add(&format!("{word} {next} {third}"));
            }
        }
    }
    let norm = counts
        .iter()
        .map(|(_, c)| c * c)
        .sum::<f32>()
        .sqrt()
        .max(1e-6);
    let base = embedding.len() as u32;
    out.extend(
        counts
            .iter()
            .map(|(b, c)| (base + *b as u32, c / norm * weight as f32)),
    );
    out
}

fn softmax(logits: [f64; 3]) -> [f64; 3] {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e = logits.map(|l| (l - max).exp());
    let total: f64 = e.iter().sum();
    e.map(|x| x / total)
}

/// Class scores; the bias is each weight vector's last entry.
fn logits(weights: &[Vec<f64>], x: &[(u32, f32)]) -> [f64; 3] {
    std::array::from_fn(|k| {
        let w = &weights[k];
        let bias = w[w.len() - 1];
        bias + x
            .iter()
            .map(|(i, v)| w[*i as usize] * *v as f64)
            .sum::<f64>()
    })
}

/// Full-batch gradient descent on the L2-regularised cross-entropy (convex: the result does
/// not depend on the start, so training is reproducible without any randomness).
fn fit(xs: &[&[(u32, f32)]], ys: &[usize], dim: usize, t: &IntentTraining) -> Vec<Vec<f64>> {
    let mut weights = vec![vec![0.0; dim + 1]; 3];
    let n = xs.len().max(1) as f64;
    for _ in 0..t.epochs {
        let mut grad = vec![vec![0.0; dim + 1]; 3];
        for (x, &y) in xs.iter().zip(ys) {
            let p = softmax(logits(&weights, x));
            for (k, g) in grad.iter_mut().enumerate() {
                let err = p[k] - f64::from(u8::from(k == y));
                for (i, v) in x.iter() {
                    g[*i as usize] += err * *v as f64;
                }
                g[dim] += err;
            }
        }
        for (w, g) in weights.iter_mut().zip(&grad) {
            for i in 0..=dim {
                let reg = if i < dim { t.l2 * w[i] } else { 0.0 };
                w[i] -= t.learning_rate * (g[i] / n + reg);
            }
        }
    }
    weights
}

/// The temperature minimising the negative log-likelihood of held-out logits (golden search).
fn fit_temperature(held: &[([f64; 3], usize, usize)]) -> f64 {
    let nll = |temperature: f64| -> f64 {
        held.iter()
            .map(|(l, y, _)| -softmax(l.map(|v| v / temperature))[*y].max(1e-12).ln())
            .sum()
    };
    let (mut lo, mut hi) = (0.05f64.ln(), 20.0f64.ln());
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..60 {
        let a = hi - phi * (hi - lo);
        let b = lo + phi * (hi - lo);
        if nll(a.exp()) < nll(b.exp()) {
            hi = b;
        } else {
            lo = a;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The indices `0..n` in the order of a shuffle seeded by `seed` (xorshift, Fisher-Yates).
fn shuffled_order(n: usize, seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for i in (1..order.len()).rev() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        order.swap(i, (state % (i as u64 + 1)) as usize);
    }
    order
}

/// `(logits, class, index)` of each example, by the model fitted on the other (shuffled) folds.
fn cross_validated_logits(
    embeddings: &[Vec<(u32, f32)>],
    ys: &[usize],
    dim: usize,
    training: &IntentTraining,
) -> Vec<([f64; 3], usize, usize)> {
    let order = shuffled_order(embeddings.len(), training.seed);
    let folds = training.folds.clamp(2, embeddings.len().max(2));
    let mut held = Vec::with_capacity(embeddings.len());
    for fold in 0..folds {
        let (mut xs, mut fold_ys, mut test) = (Vec::new(), Vec::new(), Vec::new());
        for (rank, &i) in order.iter().enumerate() {
            if rank % folds == fold {
                test.push(i);
            } else {
                xs.push(embeddings[i].as_slice());
                fold_ys.push(ys[i]);
            }
        }
        let w = fit(&xs, &fold_ys, dim, training);
        held.extend(test.iter().map(|&i| (logits(&w, &embeddings[i]), ys[i], i)));
    }
    held
}

/// The file name under which the model of the shipped corpus trained with `training` is kept:
/// it changes whenever the corpus or the settings do.
pub fn default_model_file_name(training: &IntentTraining) -> String {
    use sha2::Digest;
    let mut hash = sha2::Sha256::new();
    hash.update(DEFAULT_CORPUS.as_bytes());
    hash.update(serde_json::to_vec(training).unwrap_or_default());
    let digest = hash.finalize();
    let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
    format!("intent-model-{hex}.json")
}

impl IntentModel {
    /// Trains on the corpus's training split only.
    pub fn train(
        embedder: &Embedder,
        corpus: &[LabelledPhrase],
        training: &IntentTraining,
    ) -> Result<Self, IntentError> {
        let train: Vec<&LabelledPhrase> = corpus.iter().filter(|p| !p.held_out).collect();
        for class in InstructionIntent::ALL {
            if !train.iter().any(|p| p.intent == class) {
                return Err(IntentError::MissingClass(class.as_str()));
            }
        }
        let texts: Vec<&str> = train.iter().map(|p| p.text.as_str()).collect();
        let embeddings = embedder.embed(&texts)?;
        let ys: Vec<usize> = train.iter().map(|p| p.intent.index()).collect();
        Ok(Self::train_on_embeddings(
            &embeddings,
            &texts,
            &ys,
            embedder.dim(),
            training,
        ))
    }

    /// Trains on precomputed embeddings of `texts` (`ys` are class indices in
    /// [`InstructionIntent::ALL`] order).
    pub fn train_on_embeddings(
        embeddings: &[Vec<f32>],
        texts: &[&str],
        ys: &[usize],
        embedding_dim: usize,
        training: &IntentTraining,
    ) -> Self {
        let embeddings: Vec<Vec<(u32, f32)>> = embeddings
            .iter()
            .zip(texts)
            .map(|(e, t)| features(e, t, training))
            .collect();
        let dim = embedding_dim + training.extra_dims();
        let held = cross_validated_logits(&embeddings, ys, dim, training);
        let temperature = fit_temperature(&held);
        // The threshold below which the answer is unclear, chosen like the temperature: on the
        // cross-validated answers, maximising correct answers minus REVERSAL_COST for each rush
        // read as yield or yield as rush (the error that drives into a conflict; "unclear" only
        // loses information). Ties go to the higher, safer threshold.
        let answer = |l: &[f64; 3], threshold: f64| -> usize {
            let p = softmax(l.map(|v| v / temperature));
            let best = (0..3).fold(2, |b, k| if p[k] > p[b] { k } else { b });
            if p[best] < threshold { 2 } else { best }
        };
        let answers = |threshold: f64| -> (usize, usize) {
            held.iter().fold((0, 0), |(correct, reversed), (l, y, _)| {
                let answer = answer(l, threshold);
                (
                    correct + usize::from(answer == *y),
                    reversed + usize::from(answer != *y && answer != 2 && *y != 2),
                )
            })
        };
        let threshold = match training.threshold {
            t if t > 0.0 => t,
            _ => {
                (0..=28)
                    .map(|i| 0.34 + 0.02 * i as f64)
                    .fold((0.34, f64::NEG_INFINITY), |best, t| {
                        let (correct, reversed) = answers(t);
                        let score = correct as f64 - REVERSAL_COST * reversed as f64;
                        if score >= best.1 { (t, score) } else { best }
                    })
                    .0
            }
        };
        let (cv_correct, cv_reversals) = answers(threshold);
        let mut cv_answers = vec![InstructionIntent::Unclear; held.len()];
        for (l, _, i) in &held {
            cv_answers[*i] = InstructionIntent::ALL[answer(l, threshold)];
        }
        let xs: Vec<&[(u32, f32)]> = embeddings.iter().map(|e| e.as_slice()).collect();
        Self {
            embedding_dim,
            weights: fit(&xs, ys, dim, training),
            temperature,
            threshold,
            training: training.clone(),
            trained_on: embeddings.len(),
            cross_validated_accuracy: cv_correct as f64 / held.len().max(1) as f64,
            cross_validated_reversals: cv_reversals,
            cross_validated_answers: cv_answers,
        }
    }

    /// Reads the intent of instruction `text` whose embedding is `embedding`.
    pub fn read_embedded(&self, embedding: &[f32], text: &str) -> InstructionReading {
        let x = features(embedding, text, &self.training);
        let probabilities = softmax(logits(&self.weights, &x).map(|l| l / self.temperature));
        let (best, confidence) =
            probabilities
                .iter()
                .enumerate()
                .fold(
                    (2usize, probabilities[2]),
                    |b, (k, &p)| if p > b.1 { (k, p) } else { b },
                );
        let intent = if confidence < self.threshold {
            InstructionIntent::Unclear
        } else {
            InstructionIntent::ALL[best]
        };
        InstructionReading {
            intent,
            confidence,
            probabilities,
        }
    }

    pub fn read(&self, embedder: &Embedder, text: &str) -> Result<InstructionReading, IntentError> {
        Ok(self.read_embedded(&embedder.embed_one(text)?, text))
    }

    pub fn save(&self, path: &Path) -> Result<(), IntentError> {
        let bad = |detail: String| IntentError::ModelFile {
            path: path.display().to_string(),
            detail,
        };
        let json = serde_json::to_string(self).map_err(|e| bad(e.to_string()))?;
        // Written aside and renamed, so a crash never leaves half a model behind (and two
        // processes saving at once each rename a whole file).
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, json).map_err(|e| bad(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| bad(e.to_string()))
    }

    pub fn load(path: &Path, expected_dim: usize) -> Result<Self, IntentError> {
        let bad = |detail: String| IntentError::ModelFile {
            path: path.display().to_string(),
            detail,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let model: IntentModel = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let dim = expected_dim + model.training.extra_dims();
        let shaped = model.embedding_dim == expected_dim
            && model.weights.len() == 3
            && model.weights.iter().all(|w| w.len() == dim + 1);
        let finite = model.weights.iter().flatten().all(|w| w.is_finite())
            && model.temperature.is_finite()
            && model.temperature > 0.0;
        if !shaped {
            return Err(bad(format!(
                "weights do not fit a {expected_dim}-d embedder with 3 classes"
            )));
        }
        if !finite || !(0.0..=1.0).contains(&model.threshold) {
            return Err(bad("non-finite weights, temperature or threshold".into()));
        }
        Ok(model)
    }
}

/// Accuracy figures on a set of phrases.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IntentScore {
    pub total: usize,
    pub correct: usize,
    /// `[truth][answer]` in [`InstructionIntent::ALL`] order.
    pub confusion: [[usize; 3]; 3],
    /// Rush/yield phrases answered with the opposite intent: the dangerous error.
    pub reversed: usize,
}

impl IntentScore {
    pub fn add(&mut self, truth: InstructionIntent, answer: InstructionIntent) {
        self.total += 1;
        self.correct += usize::from(truth == answer);
        self.confusion[truth.index()][answer.index()] += 1;
        let opposite = matches!(
            (truth, answer),
            (InstructionIntent::Rush, InstructionIntent::Yield)
                | (InstructionIntent::Yield, InstructionIntent::Rush)
        );
        self.reversed += usize::from(opposite);
    }

    pub fn accuracy(&self) -> f64 {
        self.correct as f64 / self.total.max(1) as f64
    }
}
