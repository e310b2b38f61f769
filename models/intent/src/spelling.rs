//! The words of a phrase as the role reader and the word n-grams read them: lower case,
//! contractions spelt out, and informal spellings too, so both see the words they know:
//! text-speak ("u", "ur", "thru", "pls", "w8"), words run together ("gonna", "lemme",
//! "goahead"), apostrophes left out ("im", "dont", "ill"), slang for yes, no, sorry and
//! thanks, and a dropped final g on a word of going or waiting ("goin", "comin", "stoppin").

/// Lower-case words with contractions and informal spellings spelt out ("I'm" -> "i am",
/// "won't" -> "will not", "ur" -> "your").
pub(crate) fn words(text: &str) -> Vec<String> {
    let lower = text.to_lowercase().replace(['\u{2019}', '`'], "'");
    let mut out = Vec::new();
    for raw in lower.split(|c: char| !(c.is_alphanumeric() || c == '\'')) {
        let w = raw.trim_matches('\'');
        if w.is_empty() {
            continue;
        }
        let expanded: &[&str] = match w {
            "won't" => &["will", "not"],
            "can't" => &["can", "not"],
            "i'm" => &["i", "am"],
            _ => &[],
        };
        if !expanded.is_empty() {
            out.extend(expanded.iter().map(|s| s.to_string()));
        } else if spell_out(w, &mut out) {
            // Pushed in its standard spelling.
        } else if let Some(stem) = w.strip_suffix("n't") {
            out.push(stem.to_string());
            out.push("not".into());
        } else if let Some((stem, tail)) = w.split_once('\'') {
            out.push(stem.to_string());
            out.push(
                match tail {
                    "ll" => "will",
                    "m" => "am",
                    "re" => "are",
                    "ve" => "have",
                    "d" => "would",
                    "s" => "is",
                    other => other,
                }
                .to_string(),
            );
        } else {
            out.push(w.to_string());
        }
    }
    out
}

/// Pushes the standard words for `word` (lower case, quotes trimmed) onto `out`; false when
/// it is spelt as it should be.
fn spell_out(word: &str, out: &mut Vec<String>) -> bool {
    let standard: &[&str] = match word {
        "u" | "ya" | "yu" => &["you"],
        "ur" | "yr" => &["your"],
        "urs" => &["yours"],
        "im" => &["i", "am"],
        "ima" | "imma" => &["i", "am", "going", "to"],
        "ill" => &["i", "will"],
        "ive" => &["i", "have"],
        "youre" => &["you", "are"],
        "dont" => &["do", "not"],
        "cant" => &["can", "not"],
        "wont" => &["will", "not"],
        "gonna" => &["going", "to"],
        "gotta" => &["got", "to"],
        "wanna" => &["want", "to"],
        "lemme" => &["let", "me"],
        "gimme" => &["give", "me"],
        "outta" => &["out", "of"],
        "goahead" => &["go", "ahead"],
        "gwan" => &["go", "on"],
        "thru" => &["through"],
        "pls" | "plz" => &["please"],
        "w8" => &["wait"],
        "4" => &["for"],
        "m8" => &["mate"],
        "k" | "kk" => &["okay"],
        "soz" => &["sorry"],
        "ta" => &["thanks"],
        "nah" => &["no"],
        "yep" | "yup" | "yeh" => &["yes"],
        "coz" | "cuz" => &["because"],
        _ => {
            let with_g = format!("{word}g");
            if word.ends_with("in") && crate::roles::motion(&with_g).is_some() {
                out.push(with_g);
                return true;
            }
            return false;
        }
    };
    out.extend(standard.iter().map(|w| w.to_string()));
    true
}

#[cfg(test)]
mod tests {
    use crate::words;

    #[test]
    fn informal_spellings_read_as_the_words_they_stand_for() {
        for (informal, standard) in [
            ("ur turn", "your turn"),
            ("im goin thru", "i am going through"),
            ("ill w8 4 u", "i will wait for you"),
            ("lemme in pls", "let me in please"),
            ("gonna floor it", "going to floor it"),
            ("i'm stoppin, k", "i am stopping okay"),
            ("comin", "coming"),
            // Not a word of going or waiting: left alone.
            ("cabin", "cabin"),
        ] {
            assert_eq!(words(informal).join(" "), standard, "{informal}");
        }
    }
}
