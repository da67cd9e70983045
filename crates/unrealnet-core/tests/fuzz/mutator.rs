//! A deterministic mutator for the stable fuzz tests (and `scripts/fuzz.sh`).
//!
//! Seeded SplitMix64; each case applies 1-4 of: bit flips, byte overwrites
//! with interesting values, 16/32/64-bit overwrites with interesting values
//! (either byte order), length-field inflation (a small integer that looks
//! like a count or a size made huge), truncation, duplication or deletion of
//! a chunk, splicing in bytes from another corpus file, and (for text) digit
//! runs replaced by huge or negative numbers. The same seed always gives the
//! same bytes, so a failure names a seed and a case that replays it.

/// SplitMix64: small, fast, good enough to pick mutations.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9e37_79b9_7f4a_7c15)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    pub fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
}

const BYTES: [u8; 10] = [0x00, 0xff, 0x7f, 0x80, 0x01, 0xfe, 0x40, 0x20, 0x10, 0x81];
const WORDS: [u64; 14] = [
    0,
    1,
    0x7f,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    0x7fff_ffff_ffff_ffff,
    0xffff_ffff_ffff_ffff,
    0xe586_9a77,
    0x0fff_ffff,
];

/// One mutated input from `base` (and, for splicing, `other`), for the case
/// numbered `case` of a run with `seed`.
pub fn mutate(base: &[u8], other: &[u8], seed: u64, case: u64) -> Vec<u8> {
    let mut rng = Rng::new(seed.wrapping_mul(0x1000_0000_01b3) ^ case);
    let mut out = base.to_vec();
    let ops = 1 + rng.below(4);
    for _ in 0..ops {
        mutate_once(&mut out, other, &mut rng);
    }
    out
}

fn mutate_once(out: &mut Vec<u8>, other: &[u8], rng: &mut Rng) {
    if out.is_empty() {
        out.push(BYTES[rng.below(BYTES.len())]);
        return;
    }
    let len = out.len();
    match rng.below(12) {
        0 | 1 => {
            let at = rng.below(len);
            out[at] ^= 1 << rng.below(8);
        }
        2 => {
            let at = rng.below(len);
            out[at] = BYTES[rng.below(BYTES.len())];
        }
        3 | 4 => {
            // a 16/32/64-bit interesting value, little- or big-endian
            let width = [2usize, 4, 8][rng.below(3)];
            let value = if rng.chance(4) {
                rng.next_u64()
            } else {
                WORDS[rng.below(WORDS.len())]
            };
            let at = rng.below(len);
            let bytes = if rng.chance(3) {
                value.to_be_bytes()[8 - width..].to_vec()
            } else {
                value.to_le_bytes()[..width].to_vec()
            };
            for (i, b) in bytes.into_iter().enumerate() {
                if let Some(slot) = out.get_mut(at + i) {
                    *slot = b;
                }
            }
        }
        5 => inflate_length(out, rng),
        6 => {
            // truncation
            let keep = rng.below(len);
            out.truncate(keep);
        }
        7 => {
            // duplicate a chunk in place
            let from = rng.below(len);
            let n = 1 + rng.below((len - from).min(256));
            let chunk = out[from..from + n].to_vec();
            let at = rng.below(out.len() + 1);
            out.splice(at..at, chunk);
        }
        8 => {
            // delete a chunk
            let from = rng.below(len);
            let n = 1 + rng.below((len - from).min(64));
            out.drain(from..from + n);
        }
        9 => {
            // splice bytes of another corpus file over ours
            if other.is_empty() {
                return;
            }
            let from = rng.below(other.len());
            let n = 1 + rng.below((other.len() - from).min(128));
            let at = rng.below(len);
            for (i, b) in other[from..from + n].iter().enumerate() {
                if let Some(slot) = out.get_mut(at + i) {
                    *slot = *b;
                }
            }
        }
        10 => {
            // insert random bytes
            let n = 1 + rng.below(16);
            let at = rng.below(len + 1);
            let junk: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            out.splice(at..at, junk);
        }
        _ => text_number(out, rng),
    }
}

/// Finds an aligned little-endian u16/u32 holding a small non-zero value
/// (what counts, sizes and offsets look like) and makes it large.
fn inflate_length(out: &mut [u8], rng: &mut Rng) {
    let len = out.len();
    let width = if rng.chance(3) { 2 } else { 4 };
    if len < width {
        return;
    }
    let start = rng.below(len - width + 1) & !(width - 1);
    for at in (start..=len - width)
        .step_by(width)
        .chain((0..start).step_by(width))
    {
        let mut v = [0u8; 8];
        v[..width].copy_from_slice(&out[at..at + width]);
        let value = u64::from_le_bytes(v);
        if value == 0 || value > (len as u64).max(64) * 4 {
            continue;
        }
        let big = match rng.below(4) {
            0 => value.saturating_mul(1 << (8 + rng.below(16))),
            1 => value + len as u64,
            2 => u64::MAX,
            _ => value.saturating_mul(1000),
        };
        out[at..at + width].copy_from_slice(&big.to_le_bytes()[..width]);
        if width == 2 && big > 0xffff {
            out[at..at + 2].copy_from_slice(&[0xff, 0xff]);
        }
        return;
    }
}

/// For text formats: a run of ASCII digits replaced by a huge, negative or
/// odd number.
fn text_number(out: &mut Vec<u8>, rng: &mut Rng) {
    let len = out.len();
    let start = rng.below(len);
    let Some(first) = (start..len)
        .chain(0..start)
        .find(|&i| out[i].is_ascii_digit())
    else {
        return;
    };
    let mut end = first;
    while end < len && out[end].is_ascii_digit() {
        end += 1;
    }
    const NUMBERS: [&str; 9] = [
        "0",
        "-1",
        "4294967295",
        "4294967296",
        "18446744073709551615",
        "99999999999999999999",
        "2147483648",
        "1e308",
        "nan",
    ];
    let with = NUMBERS[rng.below(NUMBERS.len())].as_bytes().to_vec();
    out.splice(first..end, with);
}
