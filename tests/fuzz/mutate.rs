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

/// The second mutator (`--mutator structural`): damage of the shapes storage and cameras
/// make, mostly keeping the file's length, aimed at a FITS cube of 16-bit frames of
/// `frame_bytes` each after its header: whole 2880-byte data blocks swapped, zeroed or
/// copied over others; one frame's rows rolled (the star moved), its bytes swapped (the
/// other endianness), set to one value, or scaled; a frame copied over its neighbour; the
/// cube's shape or scaling cards (NAXISn, BITPIX, BZERO, BSCALE) given near-miss values.
pub fn structural(rng: &mut Rng, seed: &[u8], frame_bytes: usize) -> Vec<u8> {
    let mut v = seed.to_vec();
    let Some(data) = data_start(&v) else {
        return v;
    };
    let frames = (v.len() - data) / frame_bytes.max(1);
    if frames == 0 {
        return v;
    }
    let frame = |rng: &mut Rng| data + rng.below(frames) * frame_bytes;
    let blocks = (v.len() - data) / 2880;
    for _ in 0..1 + rng.below(3) {
        match rng.below(9) {
            0 if blocks > 1 => {
                let (a, b) = (rng.below(blocks), rng.below(blocks));
                for k in 0..2880 {
                    v.swap(data + a * 2880 + k, data + b * 2880 + k);
                }
            }
            1 if blocks > 0 => {
                let (a, n) = (rng.below(blocks), 1 + rng.below(8));
                let end = (data + (a + n) * 2880).min(v.len());
                v[data + a * 2880..end].fill(0);
            }
            2 if blocks > 1 => {
                let (a, b) = (rng.below(blocks), rng.below(blocks));
                let src: Vec<u8> = v[data + a * 2880..data + (a + 1) * 2880].to_vec();
                v[data + b * 2880..data + (b + 1) * 2880].copy_from_slice(&src);
            }
            3 => {
                // the frame's rows rolled by 5-40 rows of 512 bytes
                let f = frame(rng);
                let by = (5 + rng.below(36)) * 512;
                v[f..f + frame_bytes].rotate_right(by.min(frame_bytes));
            }
            4 => {
                let f = frame(rng);
                v[f..f + frame_bytes]
                    .chunks_exact_mut(2)
                    .for_each(|p| p.swap(0, 1));
            }
            5 => {
                let f = frame(rng);
                let value = [0x00u8, 0x80, 0xff][rng.below(3)];
                v[f..f + frame_bytes].fill(value);
            }
            6 => {
                // the frame's counts above the bias scaled (a gain or exposure change)
                let f = frame(rng);
                let s = [0.5, 0.7, 1.5, 2.0][rng.below(4)];
                for p in v[f..f + frame_bytes].chunks_exact_mut(2) {
                    let x = i16::from_be_bytes([p[0], p[1]]) as f64 + 32768.0;
                    let y = (100.0 + (x - 100.0) * s).clamp(0.0, 65535.0);
                    p.copy_from_slice(&((y - 32768.0) as i16).to_be_bytes());
                }
            }
            7 if frames > 1 => {
                let k = rng.below(frames - 1);
                let (a, b) = (data + k * frame_bytes, data + (k + 1) * frame_bytes);
                let src: Vec<u8> = v[a..a + frame_bytes].to_vec();
                v[b..b + frame_bytes].copy_from_slice(&src);
            }
            _ => near_miss_card(rng, &mut v[..data]),
        }
    }
    v
}

/// Where a FITS file's data start: the block after the primary header's `END` card.
fn data_start(v: &[u8]) -> Option<usize> {
    let end = v
        .chunks(80)
        .position(|c| c.starts_with(b"END") && c[3..].iter().all(|&b| b == b' '))?;
    Some(((end + 1) * 80).div_ceil(2880) * 2880)
}

/// One of the cube's shape or scaling cards given a value near its own (one more or less,
/// another BITPIX, BZERO 0 or 32767, BSCALE 2 or 0.5).
fn near_miss_card(rng: &mut Rng, header: &mut [u8]) {
    let pick: &[(&[u8], &[&str])] = &[
        (b"NAXIS1  ", &["255", "257", "128"]),
        (b"NAXIS2  ", &["255", "257", "512"]),
        (b"NAXIS3  ", &["19", "21", "1"]),
        (b"BITPIX  ", &["8", "-16", "32", "-32"]),
        (b"BZERO   ", &["0", "32767", "-32768"]),
        (b"BSCALE  ", &["2", "0.5", "-1"]),
    ];
    let (key, values) = pick[rng.below(pick.len())];
    let Some(c) = header.chunks(80).position(|c| c.starts_with(key)) else {
        return;
    };
    let value = rng.pick(values).as_bytes();
    let card = &mut header[c * 80..c * 80 + 80];
    let mut field = [b' '; 70];
    field[20 - value.len()..20].copy_from_slice(value);
    card[10..80].copy_from_slice(&field);
}
