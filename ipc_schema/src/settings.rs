//! Settings that more than one place reads — a command-line flag, the stack's TOML file and the
//! library that acts on them — defined once, with one default. Each parses from and prints as
//! the same names everywhere (`FromStr`, `Display`, serde).

use serde::{Deserialize, Serialize};

macro_rules! setting_enum {
    ($(#[$meta:meta])* $name:ident, $what:literal, default $default:ident {
        $($(#[$vmeta:meta])* $variant:ident => $text:literal $(| $alias:literal)*),+ $(,)?
    }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        pub enum $name {
            $($(#[$vmeta])* #[serde(rename = $text $(, alias = $alias)*)] $variant),+
        }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// Every name it is written as.
            pub const NAMES: &'static [&'static str] = &[$($text),+];

            pub const fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl Default for $name {
            fn default() -> Self {
                $name::$default
            }
        }

        impl std::str::FromStr for $name {
            type Err = String;

            fn from_str(text: &str) -> Result<Self, String> {
                match text {
                    $($text $(| $alias)* => Ok($name::$variant),)+
                    _ => Err(format!(
                        "{text:?} is not a {}: one of {}",
                        $what,
                        $name::NAMES.join(", ")
                    )),
                }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

setting_enum!(
    /// The format the Reasoner's LLM weights run in (`eval --weights`, `[reasoner] weights`).
    WeightChoice, "weight format", default Auto {
        /// Whichever of Q8_0 and f32 is faster on this CPU, timed at start-up.
        Auto => "auto",
        /// As the file stores them (Q4_1 for the default model: candle's slow scalar path).
        AsShipped => "as-shipped" | "as_shipped",
        /// Re-quantized to Q8_0 at load.
        Q8_0 => "q8_0" | "q8-0",
        /// Expanded to f32 at load.
        F32 => "f32",
    }
);

setting_enum!(
    /// What the Actor does when layer 1 of the retrieval finds no record within its radius
    /// (`eval --empty-layer`, `[actor] empty_layer`).
    EmptyLayerRule, "empty-layer rule", default Slower {
        /// Take SLOWER and count a fallback (the reference's rule, and the safe one).
        Slower => "slower",
        /// Use the nearest records whatever their distance.
        Nearest => "nearest" | "nearest_anyway",
        /// Keep the speed while the AV could still stop comfortably before every conflict one
        /// step later, SLOWER from then on (a fallback either way): a silent memory far from
        /// the conflict does not stop the AV there.
        SlowerWhenNeeded => "slower-when-needed" | "slower_when_needed",
        /// Search the scenario's block of every style within the same radius (what humans of
        /// the other styles in that situation taught), SLOWER when that is silent too: a
        /// style the memory has seen little of in a situation borrows its neighbours' records.
        AllStyles => "all-styles" | "all_styles",
    }
);

setting_enum!(
    /// Which part of a labelled phrase corpus a command reads (`--phrases-split`): training
    /// speaks the training split, evaluation the held-out one, so no phrasing is both learnt
    /// and tested.
    CorpusSplit, "corpus split", default HeldOut {
        Train => "train",
        HeldOut => "heldout" | "held-out",
        All => "all",
    }
);

setting_enum!(
    /// Who the simulated humans are (`--humans`, `[world] humans`).
    HumanPopulation, "human population", default Reference {
        /// The reference's three styles: every human of a style alike, speaking by its rule.
        Reference => "reference",
        /// Each human drawn from overlapping per-style distributions, boundedly rational, with
        /// its own reaction time, and speaking early (or never) in corpus phrasings.
        Mixed => "mixed",
    }
);

setting_enum!(
    /// Who writes the eHMI message (`eval --ehmi`): the language model, or the rule's fixed
    /// sentence for the action (intent, style and action are the same either way; the rule
    /// skips the message's decoding, the Reasoner's slowest part with the small model).
    EhmiSource, "eHMI source", default Model {
        Model => "model",
        Rule => "rule",
    }
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_aliases_are_accepted() {
        for w in WeightChoice::ALL {
            assert_eq!(w.as_str().parse::<WeightChoice>(), Ok(*w));
        }
        assert_eq!("q8-0".parse::<WeightChoice>(), Ok(WeightChoice::Q8_0));
        assert_eq!(
            "nearest_anyway".parse::<EmptyLayerRule>(),
            Ok(EmptyLayerRule::Nearest)
        );
        let e = "fast".parse::<WeightChoice>().expect_err("unknown name");
        assert!(e.contains("auto, as-shipped, q8_0, f32"), "{e}");
    }
}
