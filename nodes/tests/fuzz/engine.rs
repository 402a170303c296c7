//! A small mutational fuzzer for stable Rust: no compiler instrumentation, so instead of
//! code coverage it keeps an input when the target answers in a way not seen before (a
//! new error message with the numbers taken out, or a new shape of success). Readers
//! report where and why they refuse, so a new message means a new check was reached.
//!
//! Mutations know the formats a little: integers of interesting sizes at any offset
//! (counts and sizes in binary headers), numeric tokens replaced by extreme ones in text
//! (NaN, inf, huge, negative), lines duplicated, dropped or cut, CRLF, non-UTF-8 bytes,
//! splices of two corpus inputs.

use std::collections::BTreeSet;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::guard;

/// What a target made of an input: a summary of the success, or the error message.
pub type Outcome = Result<String, String>;

/// A reader under test.
pub struct Target {
    /// Name (the corpus and findings directories are named after it).
    pub name: &'static str,
    /// Runs the reader(s); panics are findings, and so are violated properties
    /// (a target panics with a message when a round trip or a message check fails).
    pub run: fn(&[u8]) -> Outcome,
    /// Inputs to start from, besides the stored corpus.
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Whether the format is text (chooses the text mutations more often).
    pub text: bool,
}

/// What a campaign found.
pub struct Report {
    pub executions: u64,
    pub corpus: usize,
    pub signatures: usize,
    pub findings: Vec<PathBuf>,
    pub slowest: Duration,
}

/// splitmix64.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
}

/// The kinds of answer in an outcome: one per reader (a target that runs several joins
/// their answers with " | "), each as its plain words. Words with digits (offsets, lines,
/// counts, hex) and quoted or odd tokens (messages quote the input's own text) are left
/// out, so that the same check reached twice gives the same answer.
fn signatures(outcome: &Outcome) -> Vec<String> {
    let (tag, text) = match outcome {
        Ok(s) => ("ok", s.as_str()),
        Err(e) => ("err", e.as_str()),
    };
    text.split(" | ")
        .map(|part| {
            let mut sig = String::from(tag);
            let mut quoted = false;
            for token in part.split_whitespace().take(24) {
                let opens = token.starts_with(['`', '"', '\'']);
                let closes = token.ends_with(['`', '"', '\'']) && (token.len() > 1 || !opens);
                if quoted || opens {
                    quoted = !closes || (quoted && opens && token.len() == 1);
                    continue;
                }
                let word = token.trim_matches(|c: char| ":,;.()[]".contains(c));
                if !word.is_empty()
                    && word
                        .chars()
                        .all(|c| c.is_ascii_alphabetic() || c == '-' || c == '_')
                {
                    sig.push(' ');
                    sig.push_str(word);
                }
            }
            sig
        })
        .collect()
}

/// The most inputs a campaign adds to the stored corpus (it lives in the repository).
const MAX_STORED: usize = 150;

/// The most inputs kept in memory; past it a new one replaces a random old one.
const MAX_CORPUS: usize = 4096;

const INTERESTING_U64: [u64; 14] = [
    0,
    1,
    2,
    3,
    0x7F,
    0xFF,
    0xFFFF,
    0x7FFF_FFFF,
    0x8000_0000,
    0xFFFF_FFFF,
    1 << 32,
    1 << 40,
    1 << 60,
    u64::MAX,
];

const INTERESTING_F64: [f64; 8] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -1.0,
    1e308,
    -1e308,
    f64::MIN_POSITIVE,
];

const TOKENS: [&str; 22] = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    ".nan",
    ".inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "1e-320",
    "18446744073709551616",
    "99999999999999999999999",
    "4294967296",
    "2147483648",
    "1000000000000",
    "",
    "\"",
    "[",
    "]",
    "{",
    "\u{00e9}",
];

fn is_number_byte(b: u8) -> bool {
    b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'+' || b == b'e' || b == b'E'
}

/// Byte ranges of numeric tokens.
fn numbers(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < data.len() {
        if data[i].is_ascii_digit() {
            let mut s = i;
            while s > 0 && is_number_byte(data[s - 1]) {
                s -= 1;
            }
            let mut e = i;
            while e < data.len() && is_number_byte(data[e]) {
                e += 1;
            }
            out.push((s, e));
            i = e;
        } else {
            i += 1;
        }
    }
    out
}

fn line_starts(data: &[u8]) -> Vec<usize> {
    let mut v = vec![0];
    v.extend(
        data.iter()
            .enumerate()
            .filter(|(_, b)| **b == b'\n')
            .map(|(i, _)| i + 1)
            .filter(|&i| i < data.len()),
    );
    v
}

fn splice_range(data: &mut Vec<u8>, start: usize, end: usize, with: &[u8]) {
    let end = end.min(data.len());
    let start = start.min(end);
    data.splice(start..end, with.iter().copied());
}

/// One mutation of `data` in place.
fn mutate_once(rng: &mut Rng, data: &mut Vec<u8>, other: &[u8], text: bool) {
    let len = data.len();
    let pick = if text { rng.below(14) } else { rng.below(11) };
    match pick {
        0 if len > 0 => {
            let i = rng.below(len);
            data[i] ^= 1 << rng.below(8);
        }
        1 if len > 0 => {
            let i = rng.below(len);
            data[i] = [0, 0xFF, 0x7F, 0x80, b'\n', b'\r', b' ', b'-'][rng.below(8)];
        }
        2 if len >= 4 => {
            // An integer of an interesting size, as a 4- or 8-byte little-endian field.
            let v = INTERESTING_U64[rng.below(INTERESTING_U64.len())];
            let wide = rng.chance(2) && len >= 8;
            let w = if wide { 8 } else { 4 };
            let i = rng.below(len - w + 1);
            let bytes = v.to_le_bytes();
            data[i..i + w].copy_from_slice(&bytes[..w]);
        }
        3 if len >= 8 => {
            let v = INTERESTING_F64[rng.below(INTERESTING_F64.len())];
            // Aligned to 8 more often than not: most of our binary fields are.
            let mut i = rng.below(len - 7);
            if rng.chance(2) {
                i -= i % 8;
            }
            data[i..i + 8].copy_from_slice(&v.to_le_bytes());
        }
        4 if len > 0 => data.truncate(rng.below(len)),
        5 => {
            let n = 1 + rng.below(32);
            let at = rng.below(len + 1);
            let junk: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
            splice_range(data, at, at, &junk);
        }
        6 if len > 1 => {
            let a = rng.below(len);
            let b = (a + 1 + rng.below(64)).min(len);
            data.drain(a..b);
        }
        7 if len > 1 => {
            let a = rng.below(len);
            let b = (a + 1 + rng.below(256)).min(len);
            let chunk = data[a..b].to_vec();
            let at = rng.below(len + 1);
            splice_range(data, at, at, &chunk);
        }
        8 if !other.is_empty() => {
            // Splice: a prefix of this input and a suffix of another.
            let cut = rng.below(len + 1);
            let from = rng.below(other.len());
            data.truncate(cut);
            data.extend_from_slice(&other[from..]);
        }
        9 if len > 0 => {
            let i = rng.below(len);
            data[i] = data[i].wrapping_add(1 + rng.below(3) as u8);
        }
        10 if len > 0 => data.truncate(len - 1 - rng.below(len.min(16))),
        11 => {
            let nums = numbers(data);
            if !nums.is_empty() {
                let (s, e) = nums[rng.below(nums.len())];
                let tok = TOKENS[rng.below(TOKENS.len())];
                splice_range(data, s, e, tok.as_bytes());
            }
        }
        12 => {
            let starts = line_starts(data);
            let k = rng.below(starts.len());
            let s = starts[k];
            let e = starts.get(k + 1).copied().unwrap_or(len);
            match rng.below(4) {
                0 => {
                    data.drain(s..e);
                }
                1 => {
                    let line = data[s..e].to_vec();
                    splice_range(data, e, e, &line);
                }
                2 => {
                    // CRLF line ends everywhere.
                    let mut out = Vec::with_capacity(len + starts.len());
                    for &b in data.iter() {
                        if b == b'\n' {
                            out.push(b'\r');
                        }
                        out.push(b);
                    }
                    *data = out;
                }
                _ => splice_range(data, s, s, &[0xC3, 0x28, b' ']),
            }
        }
        _ => {
            if len > 0 {
                let i = rng.below(len);
                data.insert(
                    i,
                    TOKENS[rng.below(TOKENS.len())]
                        .bytes()
                        .next()
                        .unwrap_or(b'0'),
                );
            }
        }
    }
}

fn mutate(rng: &mut Rng, data: &[u8], other: &[u8], text: bool) -> Vec<u8> {
    let mut out = data.to_vec();
    for _ in 0..1 + rng.below(4) {
        mutate_once(rng, &mut out, other, text);
    }
    out.truncate(1 << 20);
    out
}

/// Runs one input, catching a panic as a finding.
pub fn execute(target: &Target, input: &[u8]) -> Result<Outcome, String> {
    guard::set_input(input);
    let r = std::panic::catch_unwind(AssertUnwindSafe(|| (target.run)(input)));
    guard::clear();
    r.map_err(|p| {
        p.downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "panic".into())
    })
}

/// The files in `dir`, sorted by name, read whole.
pub fn read_dir_files(dir: &Path) -> Vec<Vec<u8>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    paths.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

/// Where to keep what a campaign learns.
pub struct Dirs {
    /// The stored corpus (read; written only when `grow`).
    pub corpus: PathBuf,
    /// Where findings (panics, property failures, crashes, slow inputs) go.
    pub findings: PathBuf,
    /// Whether new-signature inputs are added to the stored corpus.
    pub grow: bool,
}

/// Runs `target` for `budget`: the stored corpus and seeds first, then mutations.
pub fn campaign(target: &Target, dirs: &Dirs, budget: Duration, seed: u64) -> Report {
    let _ = std::fs::create_dir_all(&dirs.findings);
    guard::install(&dirs.findings.join(format!("crash-{}", std::process::id())));
    let mut rng = Rng::new(seed);
    let show_signatures = std::env::var("DRAGFLOW_FUZZ_SHOW").is_ok();
    let mut corpus: Vec<Vec<u8>> = (target.seeds)();
    corpus.extend(read_dir_files(&dirs.corpus));
    let mut seen: BTreeSet<String> = BTreeSet::new();
    let mut report = Report {
        executions: 0,
        corpus: 0,
        signatures: 0,
        findings: Vec::new(),
        slowest: Duration::ZERO,
    };
    let record = |input: &[u8], why: &str, report: &mut Report| {
        let name = format!("{}-{}", why, &blake3::hash(input).to_hex()[..16]);
        let path = dirs.findings.join(name);
        let _ = std::fs::write(&path, input);
        eprintln!(
            "fuzz {}: {why} ({} bytes) -> {}",
            target.name,
            input.len(),
            path.display()
        );
        report.findings.push(path);
    };
    let run = |input: &[u8], report: &mut Report, seen: &mut BTreeSet<String>| -> bool {
        report.executions += 1;
        let t0 = Instant::now();
        let outcome = execute(target, input);
        let took = t0.elapsed();
        report.slowest = report.slowest.max(took);
        if took > Duration::from_secs(2) {
            record(input, "slow", report);
        }
        match outcome {
            Err(panic) => {
                record(input, "panic", report);
                eprintln!("  {}", panic.lines().next().unwrap_or_default());
                false
            }
            Ok(o) => {
                let mut new = false;
                for sig in signatures(&o) {
                    if show_signatures && seen.len() < 40 && !seen.contains(&sig) {
                        eprintln!("  new answer: {sig}");
                    }
                    new |= seen.insert(sig);
                }
                new
            }
        }
    };
    let initial = std::mem::take(&mut corpus);
    for input in initial {
        if run(&input, &mut report, &mut seen) || corpus.is_empty() {
            corpus.push(input);
        }
    }
    let mut stored = read_dir_files(&dirs.corpus).len();
    let start = Instant::now();
    while start.elapsed() < budget {
        for _ in 0..64 {
            let a = rng.below(corpus.len());
            let b = rng.below(corpus.len());
            let input = mutate(&mut rng, &corpus[a], &corpus[b], target.text);
            if run(&input, &mut report, &mut seen) {
                if dirs.grow && input.len() <= 16 * 1024 && stored < MAX_STORED {
                    stored += 1;
                    let _ = std::fs::create_dir_all(&dirs.corpus);
                    let name = blake3::hash(&input).to_hex()[..16].to_string();
                    let _ = std::fs::write(dirs.corpus.join(name), &input);
                }
                if corpus.len() < MAX_CORPUS {
                    corpus.push(input);
                } else {
                    let victim = rng.below(corpus.len());
                    corpus[victim] = input;
                }
            }
        }
    }
    report.corpus = corpus.len();
    report.signatures = seen.len();
    report
}
