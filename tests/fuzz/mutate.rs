//! Mutations, from a seeded generator (splitmix64: the same seed gives the same mutants on
//! every machine). Binary inputs get byte-level damage; FITS headers and TOML text also get
//! their values replaced by awkward ones, where a reader's validation is tested rather than
//! its framing.

/// Which mutations suit an input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A FITS file: 2880-byte blocks of 80-character header cards, then data.
    Fits,
    /// A binary container (MCAP).
    Binary,
    /// TOML text.
    Text,
}

pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9e3779b97f4a7c15)
    }
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    pub fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

/// Values a header card or a TOML key may be given.
const AWKWARD: &[&str] = &[
    "0",
    "-1",
    "-4.",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "100000",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "2147483647",
    "65535",
    "'abc'",
    "''",
    "T",
    "F",
    "\"\"",
    "\"x\"",
    "[]",
    "[1e9, 1e9]",
    "{}",
    "true",
    "0.0",
    "-0.0",
    "1e6",
    "3",
    "8",
    "16",
    "-32",
    "-64",
    "64",
    "'2016-13-45T99:99:99'",
];

/// Bytes that often matter.
const BYTES: &[u8] = &[
    0, 1, 0x7f, 0x80, 0xff, b' ', b'=', b'\'', b'\n', b'0', b'9', b'-',
];

/// `seed` with 1-8 mutations of a kind suited to `kind`.
pub fn mutant(rng: &mut Rng, seed: &[u8], kind: Kind) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..1 + rng.below(8) {
        let structured = kind != Kind::Binary && rng.below(3) > 0;
        if structured {
            match kind {
                Kind::Fits => header_value(rng, &mut v),
                _ => text_value(rng, &mut v),
            }
        } else {
            bytes(rng, &mut v, kind);
        }
    }
    v
}

fn bytes(rng: &mut Rng, v: &mut Vec<u8>, kind: Kind) {
    if v.is_empty() {
        v.push(*rng.pick(BYTES));
        return;
    }
    // a FITS file's damage is aimed at the header half the time
    let span = if kind == Kind::Fits && rng.below(2) == 0 {
        v.len().min(2880 * 2)
    } else {
        v.len()
    };
    let at = rng.below(span);
    match rng.below(7) {
        0 => v[at] ^= 1 << rng.below(8),
        1 => v[at] = *rng.pick(BYTES),
        2 => v.insert(at, *rng.pick(BYTES)),
        3 => {
            v.remove(at);
        }
        4 => {
            let n = 1 + rng.below(64.min(v.len() - at));
            let block: Vec<u8> = v[at..at + n].to_vec();
            let to = rng.below(v.len());
            v.splice(to..to, block);
        }
        5 => v.truncate(at),
        _ => {
            // a 4-byte length or count field set to something large, small or negative
            let n = [0u32, 1, 0x7fff_ffff, 0xffff_ffff, 0x0010_0000][rng.below(5)];
            for (k, b) in n.to_le_bytes().iter().enumerate() {
                if at + k < v.len() {
                    v[at + k] = *b;
                }
            }
        }
    }
}

/// Replaces the value of one header card (`KEY     = value / comment`) in the first blocks.
fn header_value(rng: &mut Rng, v: &mut [u8]) {
    let cards = (v.len().min(2880 * 2)) / 80;
    if cards == 0 {
        return;
    }
    let c = rng.below(cards) * 80;
    let card = &mut v[c..c + 80];
    if card[8] != b'=' {
        return;
    }
    let value = rng.pick(AWKWARD).as_bytes();
    let mut field = [b' '; 70];
    // numbers right-justified to column 30 (fixed format), strings from column 11
    let start = if value.first() == Some(&b'\'') {
        0
    } else {
        20usize.saturating_sub(value.len())
    };
    field[start..start + value.len().min(70)].copy_from_slice(&value[..value.len().min(70)]);
    card[10..80].copy_from_slice(&field);
}

/// Replaces the value on one `key = value` line of TOML text, or drops or repeats a line.
fn text_value(rng: &mut Rng, v: &mut Vec<u8>) {
    let text = String::from_utf8_lossy(v).into_owned();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return;
    }
    let i = rng.below(lines.len());
    match rng.below(6) {
        0 => {
            lines.remove(i);
        }
        1 => {
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        _ => {
            if let Some(eq) = lines[i].find('=') {
                let key = lines[i][..eq].to_string();
                lines[i] = format!("{key}= {}", rng.pick(AWKWARD));
            }
        }
    }
    *v = (lines.join("\n") + "\n").into_bytes();
}
