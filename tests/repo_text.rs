//! The repository's text speaks of the project: its commands, commits, dates and machines.
//! Two checks over the tracked files (`git ls-files`, read from the working tree):
//! - no line of README.md or docs/*.md is over 400 characters;
//! - no text file uses a word for how the work was organised: the bare word for a working
//!   period (spelt below from two halves, so that this file does not match itself), or an
//!   ordinal followed by that word, by "turn" or by "day" ("the twelfth ...").
//!
//! Words are compared whole and case-insensitively, so "return" or a hue in "turns" pass.
use std::path::{Path, PathBuf};
use std::process::Command;

const MAX_DOC_LINE: usize = 400;

/// The bare words: a working period, singular and plural.
const BARE: [&str; 2] = [concat!("ses", "sion"), concat!("ses", "sions")];

/// Nouns that an ordinal turns into a count of working periods.
const AFTER_ORDINAL: [&str; 6] = [
    concat!("ses", "sion"),
    concat!("ses", "sions"),
    concat!("tu", "rn"),
    concat!("tu", "rns"),
    concat!("d", "ay"),
    concat!("d", "ays"),
];

const ORDINALS: [&str; 20] = [
    "first",
    "second",
    "third",
    "fourth",
    "fifth",
    "sixth",
    "seventh",
    "eighth",
    "ninth",
    "tenth",
    "eleventh",
    "twelfth",
    "thirteenth",
    "fourteenth",
    "fifteenth",
    "sixteenth",
    "seventeenth",
    "eighteenth",
    "nineteenth",
    "twentieth",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The tracked files, relative to the repository root.
fn tracked() -> Vec<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root())
        .args(["ls-files", "-z"])
        .output()
        .expect("running git ls-files");
    assert!(
        out.status.success(),
        "git ls-files: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("file names in UTF-8")
        .split('\0')
        .filter(|p| !p.is_empty())
        .map(str::to_string)
        .collect()
}

/// A file's text, or None for a binary file (a NUL byte or invalid UTF-8) or one deleted from
/// the working tree.
fn text(path: &Path) -> Option<String> {
    let bytes = std::fs::read(path).ok()?;
    if bytes.contains(&0) {
        return None;
    }
    String::from_utf8(bytes).ok()
}

fn is_ordinal(w: &str) -> bool {
    ORDINALS.contains(&w)
        || ["st", "nd", "rd", "th"].iter().any(|s| {
            w.strip_suffix(s)
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
        })
}

/// The forbidden words of `text`, each as `line N: words`. Words are runs of letters and digits,
/// lower-cased; an ordinal and its noun may stand on two lines.
fn forbidden(text: &str) -> Vec<String> {
    let mut words: Vec<(usize, String)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        for w in line.split(|c: char| !c.is_alphanumeric()) {
            if !w.is_empty() {
                words.push((n + 1, w.to_lowercase()));
            }
        }
    }
    let mut hits = Vec::new();
    for (i, (n, w)) in words.iter().enumerate() {
        if BARE.contains(&w.as_str()) {
            hits.push(format!("line {n}: {w}"));
        } else if is_ordinal(w) {
            if let Some((_, next)) = words.get(i + 1) {
                if AFTER_ORDINAL.contains(&next.as_str()) {
                    hits.push(format!("line {n}: {w} {next}"));
                }
            }
        }
    }
    hits
}

/// The lines of `text` over `MAX_DOC_LINE` characters, as `line N: M characters`.
fn long_lines(text: &str) -> Vec<String> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.chars().count() > MAX_DOC_LINE)
        .map(|(n, l)| format!("line {}: {} characters", n + 1, l.chars().count()))
        .collect()
}

fn is_doc_page(path: &str) -> bool {
    path == "README.md"
        || path
            .strip_prefix("docs/")
            .is_some_and(|p| p.ends_with(".md") && !p.contains('/'))
}

#[test]
fn the_checks_find_what_they_look_for() {
    let word = BARE[0];
    assert_eq!(forbidden(&format!("a {} b", word.to_uppercase())).len(), 1);
    // the bare word, and an ordinal with its noun on the next line
    assert_eq!(forbidden(&format!("the twelfth\n{word}")).len(), 2);
    assert_eq!(
        forbidden(&format!("the twelfth\n{}", AFTER_ORDINAL[2])).len(),
        1
    );
    assert_eq!(
        forbidden(&format!("the 12th {}", AFTER_ORDINAL[2])).len(),
        1
    );
    assert_eq!(
        forbidden(&format!("on the fourth {}", AFTER_ORDINAL[4])).len(),
        1
    );
    // other senses and other nouns pass: a return, hue turns, a second run, a second tree
    assert!(
        forbidden("return it; shift the hue by turns; a second run; the second tree").is_empty()
    );
    assert!(forbidden(&format!("{word}ize")).is_empty());
    assert!(long_lines(&"é".repeat(MAX_DOC_LINE)).is_empty());
    assert_eq!(long_lines(&"x".repeat(MAX_DOC_LINE + 1)).len(), 1);
    assert!(is_doc_page("README.md") && is_doc_page("docs/results.md"));
    assert!(!is_doc_page("docs/results/test_isa.md") && !is_doc_page("tools/README.md"));
}

#[test]
fn tracked_text_names_commits_dates_and_machines_and_doc_lines_stay_short() {
    let files = tracked();
    assert!(files.iter().any(|f| f == "README.md"), "{files:?}");
    let mut bad = Vec::new();
    for f in &files {
        let Some(t) = text(&root().join(f)) else {
            continue;
        };
        bad.extend(forbidden(&t).into_iter().map(|h| format!("{f}: {h}")));
        if is_doc_page(f) {
            bad.extend(long_lines(&t).into_iter().map(|h| format!("{f}: {h}")));
        }
    }
    assert!(
        bad.is_empty(),
        "{} problems (a word about how the work was organised: name a commit or a date; a doc \
         line over {MAX_DOC_LINE} characters: split it):\n{}",
        bad.len(),
        bad.join("\n")
    );
}
