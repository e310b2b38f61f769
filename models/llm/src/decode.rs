//! Continuing text: greedy generation, option scoring and drafted decoding on one model state.

use crate::{KvCache, Llm, LlmError};
use candle_core::Tensor;

/// Where greedy generation stops (besides its token budget).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// At the end of the assistant's turn.
    EndOfTurn,
    /// At the end of the turn or of the line, whichever comes first.
    EndOfLine,
    /// Also after the first sentence: a token ending in '.', '!' or '?' is kept and ends it.
    EndOfSentence,
}

/// The model state after a prefix and whatever was fed since: the Reasoner's chain of thought
/// is written field by field into one of these, so nothing is computed twice.
pub struct Continuation<'a> {
    pub(crate) llm: &'a Llm,
    pub(crate) cache: KvCache,
    /// Next-token logits after everything fed so far (None before the first feed).
    pub(crate) logits: Option<Tensor>,
}

/// How a drafted generation went: drafted tokens the model confirmed, and forward passes run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DraftStats {
    /// Tokens written.
    pub tokens: usize,
    pub accepted_tokens: usize,
    pub forward_passes: usize,
    /// The pass that fed the prompt (with a first draft), when there was one.
    pub prompt_pass_ns: u64,
}

impl Continuation<'_> {
    /// Tokens in the context so far (prefix included).
    pub fn position(&self) -> usize {
        self.cache.len()
    }

    /// Appends `text` in one forward pass.
    pub fn feed(&mut self, text: &str) -> Result<(), LlmError> {
        let ids = self.llm.encode(text)?;
        self.feed_ids(&ids)
    }

    /// Appends already tokenized text in one forward pass.
    pub fn feed_ids(&mut self, ids: &[u32]) -> Result<(), LlmError> {
        if ids.is_empty() {
            return Ok(());
        }
        let logits = self.llm.model.forward(ids, &mut self.cache, 1)?;
        self.logits = Some(logits.squeeze(0)?);
        Ok(())
    }

    /// `count` greedy tokens after what was fed, never stopping (for timing and comparing
    /// runtimes token for token).
    pub fn greedy_ids(&mut self, count: usize) -> Result<Vec<u32>, LlmError> {
        let mut ids = Vec::with_capacity(count);
        for _ in 0..count {
            let id = self.next_logits()?.argmax(0)?.to_scalar::<u32>()?;
            ids.push(id);
            self.feed_ids(&[id])?;
        }
        Ok(ids)
    }

    pub(crate) fn next_logits(&self) -> Result<&Tensor, LlmError> {
        self.logits
            .as_ref()
            .ok_or_else(|| LlmError::Tokenizer("nothing fed after the prefix yet".into()))
    }

    /// Log-probability of each option as the next text (summed over its tokens); the state is
    /// left as it was. A multi-token option costs one forward pass over its tokens.
    pub fn option_log_probs(&self, options: &[&str]) -> Result<Vec<f64>, LlmError> {
        let first = self.next_logits()?;
        let first_log_probs = candle_nn::ops::log_softmax(first, 0)?;
        let mut scores = Vec::with_capacity(options.len());
        for option in options {
            let ids = self.llm.encode(option)?;
            let Some((head, rest)) = ids.split_first() else {
                return Err(LlmError::Tokenizer(format!(
                    "option {option:?} has no tokens"
                )));
            };
            let mut total = first_log_probs.get(*head as usize)?.to_scalar::<f32>()? as f64;
            if !rest.is_empty() {
                let mut cache = self.cache.clone();
                let fed = &ids[..ids.len() - 1];
                let logits = self.llm.model.forward(fed, &mut cache, fed.len())?;
                let log_probs = candle_nn::ops::log_softmax(&logits, 1)?;
                for (row, id) in rest.iter().enumerate() {
                    total += log_probs.get(row)?.get(*id as usize)?.to_scalar::<f32>()? as f64;
                }
            }
            scores.push(total);
        }
        Ok(scores)
    }

    /// Whether `token` ends the text before it is written.
    fn stops(&self, token: u32, stop: Stop) -> bool {
        token == self.llm.end_of_turn
            || (stop != Stop::EndOfTurn && self.llm.newline_tokens.contains(&token))
    }

    /// Whether the text ends after `token` is written.
    fn ends_after(&self, token: u32, stop: Stop) -> bool {
        stop == Stop::EndOfSentence && self.llm.sentence_end_tokens.contains(&token)
    }

    /// Greedy decoding of at most `max_tokens` tokens; the generated tokens (not the stop
    /// token, nor a sentence's closing token with [`Stop::EndOfSentence`]) stay in the context.
    pub fn generate(&mut self, max_tokens: usize, stop: Stop) -> Result<String, LlmError> {
        Ok(self.generate_drafted(max_tokens, stop, &[])?.0)
    }

    /// Greedy decoding that checks drafts: whenever a draft continues the tokens written so
    /// far, its remaining tokens are fed in one forward pass and kept as far as they are what
    /// greedy decoding picks, so the text is the one [`Continuation::generate`] writes (up to
    /// floating-point ties) in fewer passes. Drafts are token sequences, typically earlier
    /// messages, most likely first; one that is wrong costs its length in extra work, nothing
    /// else.
    pub fn generate_drafted(
        &mut self,
        max_tokens: usize,
        stop: Stop,
        drafts: &[Vec<u32>],
    ) -> Result<(String, DraftStats), LlmError> {
        let next = self.next_logits()?.argmax(0)?.to_scalar::<u32>()?;
        self.decode_drafted(
            Vec::new(),
            next,
            max_tokens,
            stop,
            drafts,
            DraftStats::default(),
        )
    }

    /// Feeds `ids` and writes greedily what follows, as [`Continuation::generate_drafted`];
    /// the first draft rides along with `ids` in the same forward pass, so a message that
    /// repeats an earlier one costs one pass in all. `prompt_pass_ns` in the statistics is that
    /// pass; `forward_passes` counts the ones after it.
    pub fn feed_then_generate_drafted(
        &mut self,
        ids: &[u32],
        max_tokens: usize,
        stop: Stop,
        drafts: &[Vec<u32>],
    ) -> Result<(String, DraftStats), LlmError> {
        if ids.is_empty() {
            return self.generate_drafted(max_tokens, stop, drafts);
        }
        let guess = drafts
            .first()
            .map_or(&[][..], |d| &d[..d.len().min(max_tokens)]);
        let started = std::time::Instant::now();
        let mut out = Vec::new();
        let (next, kept, ended) = self.feed_checked(ids, guess, stop, &mut out)?;
        let stats = DraftStats {
            accepted_tokens: kept,
            prompt_pass_ns: started.elapsed().as_nanos() as u64,
            ..DraftStats::default()
        };
        if ended {
            return self.finish(out, stats);
        }
        self.decode_drafted(out, next, max_tokens, stop, drafts, stats)
    }

    /// Feeds `known` (certainly in the text) and `guess` (a draft after it) in one pass, and
    /// keeps the guess as far as greedy decoding agrees, appending it to `out`. Returns the
    /// greedy token after what was kept, how many guessed tokens were kept, and whether a
    /// sentence ended.
    fn feed_checked(
        &mut self,
        known: &[u32],
        guess: &[u32],
        stop: Stop,
        out: &mut Vec<u32>,
    ) -> Result<(u32, usize, bool), LlmError> {
        let fed: Vec<u32> = known.iter().chain(guess).copied().collect();
        let before = self.cache.len();
        let logits = self
            .llm
            .model
            .forward(&fed, &mut self.cache, guess.len() + 1)?;
        // picks[i]: the greedy token after `known` and the first i guessed tokens.
        let picks = crate::transformer::argmax_rows(&logits)?;
        let (mut kept, mut ended) = (0, false);
        while !ended
            && kept < guess.len()
            && picks[kept] == guess[kept]
            && !self.stops(guess[kept], stop)
        {
            out.push(guess[kept]);
            ended = self.ends_after(guess[kept], stop);
            kept += 1;
        }
        self.cache.truncate(before + known.len() + kept);
        self.logits = Some(logits.get(kept)?);
        Ok((picks[kept], kept, ended))
    }

    fn decode_drafted(
        &mut self,
        mut out: Vec<u32>,
        mut next: u32,
        max_tokens: usize,
        stop: Stop,
        drafts: &[Vec<u32>],
        mut stats: DraftStats,
    ) -> Result<(String, DraftStats), LlmError> {
        while out.len() < max_tokens && !self.stops(next, stop) {
            out.push(next);
            if self.ends_after(next, stop) {
                // Written, not fed: nothing follows a finished sentence here.
                break;
            }
            let room = max_tokens - out.len();
            // The first draft (the caller orders them) that continues what is written.
            let draft = drafts
                .iter()
                .find(|d| d.len() > out.len() && d.starts_with(&out))
                .map_or(&[][..], |d| &d[out.len()..d.len().min(out.len() + room)]);
            let (after, kept, ended) = self.feed_checked(&[next], draft, stop, &mut out)?;
            stats.forward_passes += 1;
            stats.accepted_tokens += kept;
            next = after;
            if ended {
                break;
            }
        }
        self.finish(out, stats)
    }

    fn finish(
        &self,
        out: Vec<u32>,
        mut stats: DraftStats,
    ) -> Result<(String, DraftStats), LlmError> {
        stats.tokens = out.len();
        let text = self
            .llm
            .tokenizer
            .decode(&out, true)
            .map_err(|e| LlmError::Tokenizer(e.to_string()))?;
        Ok((text, stats))
    }
}
