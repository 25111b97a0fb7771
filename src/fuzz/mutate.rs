//! Input mutation: AFL-style "havoc" stacks of byte edits on valid seeds, plus text edits for
//! the text formats (YAML, JSON, KITTI-style calibration lines).
//!
//! Each case's input is a pure function of `(seed index, rng)`, and the driver seeds the rng
//! from `(run seed, case number)`, so any case can be regenerated from its number.

use rand::Rng;
use rand::rngs::StdRng;

/// Values that break length fields, counts and sizes.
const INTERESTING_32: [u32; 12] = [
    0,
    1,
    2,
    3,
    4,
    0x7f,
    0x80,
    0xff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
];

/// Tokens that break text parsers: numbers at the edges, YAML structure, deep nesting.
const TEXT_TOKENS: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e999",
    "nan",
    ".nan",
    "-.inf",
    "inf",
    "NaN",
    "Infinity",
    "0x7fffffff",
    "18446744073709551616",
    "-9223372036854775809",
    "1.0e-320",
    "null",
    "~",
    "true",
    "\"\"",
    "[]",
    "{}",
    ": ",
    "- ",
    "[",
    "{",
    "]",
    "}",
    ",",
    "\"",
    "'",
    "&a ",
    "*a",
    "!!binary ",
    "!!float ",
    "<<: *a",
    "\t",
    "\n",
    "#",
    "%YAML 1.2\n---\n",
    "\u{feff}",
    "\u{0}",
    "é",
];

/// What a target's inputs are, for the mutation mix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// Binary: byte edits only.
    Binary,
    /// Text: byte edits and token/line edits.
    Text,
}

/// Mutates seeds into fuzz cases.
#[derive(Debug)]
pub struct Mutator<'a> {
    seeds: &'a [Vec<u8>],
    kind: InputKind,
    /// Where edits concentrate for large binary seeds (the first and last `focus` bytes: file
    /// headers, zip central directories); `None` spreads them evenly.
    focus: Option<usize>,
}

impl<'a> Mutator<'a> {
    /// A mutator over `seeds` (at least one).
    pub fn new(seeds: &'a [Vec<u8>], kind: InputKind, focus: Option<usize>) -> Self {
        assert!(!seeds.is_empty(), "a fuzz target needs at least one seed");
        Self { seeds, kind, focus }
    }

    /// One case: a seed with a stack of 1–16 edits.
    pub fn case(&self, rng: &mut StdRng) -> Vec<u8> {
        let mut data = self.seeds[rng.random_range(0..self.seeds.len())].clone();
        let edits = 1usize << rng.random_range(0..=4);
        for _ in 0..rng.random_range(1..=edits) {
            if self.kind == InputKind::Text && rng.random_bool(0.5) {
                self.text_edit(&mut data, rng);
            } else {
                self.byte_edit(&mut data, rng);
            }
        }
        data
    }

    fn offset(&self, len: usize, rng: &mut StdRng) -> usize {
        if len == 0 {
            return 0;
        }
        match self.focus {
            Some(f) if len > 2 * f && rng.random_bool(0.8) => {
                if rng.random_bool(0.5) {
                    rng.random_range(0..f)
                } else {
                    len - 1 - rng.random_range(0..f)
                }
            }
            _ => rng.random_range(0..len),
        }
    }

    fn block(&self, len: usize, rng: &mut StdRng) -> (usize, usize) {
        let at = self.offset(len, rng);
        let max = (len - at).min(if rng.random_bool(0.9) { 32 } else { 4096 });
        (at, rng.random_range(1..=max.max(1)).min(len - at))
    }

    fn byte_edit(&self, data: &mut Vec<u8>, rng: &mut StdRng) {
        let len = data.len();
        if len == 0 {
            data.extend((0..rng.random_range(1..16)).map(|_| rng.random::<u8>()));
            return;
        }
        match rng.random_range(0..14) {
            0 => {
                let at = self.offset(len, rng);
                data[at] ^= 1 << rng.random_range(0..8);
            }
            1 => {
                let at = self.offset(len, rng);
                data[at] = rng.random();
            }
            2 => {
                let at = self.offset(len, rng);
                data[at] = [0u8, 1, 0x7f, 0x80, 0xff][rng.random_range(0..5)];
            }
            3 | 4 => {
                // A 32-bit value, often 4-aligned (CDR lengths and counts are).
                let mut at = self.offset(len, rng);
                if rng.random_bool(0.7) {
                    at &= !3;
                }
                let v = INTERESTING_32[rng.random_range(0..INTERESTING_32.len())];
                let bytes = if rng.random_bool(0.8) {
                    v.to_le_bytes()
                } else {
                    v.to_be_bytes()
                };
                put(data, at, &bytes);
            }
            5 => {
                let at = self.offset(len, rng) & !7;
                let v: u64 =
                    [0, u64::MAX, i64::MAX as u64, 1 << 32, 1 << 40][rng.random_range(0..5)];
                put(data, at, &v.to_le_bytes());
            }
            6 => {
                // Nudge a little-endian u32 (a length field) by a small amount.
                let at = self.offset(len, rng) & !3;
                if at + 4 <= len {
                    let v = u32::from_le_bytes(data[at..at + 4].try_into().unwrap_or([0; 4]));
                    let d = rng.random_range(1..=16u32);
                    let v = if rng.random_bool(0.5) {
                        v.wrapping_add(d)
                    } else {
                        v.wrapping_sub(d)
                    };
                    data[at..at + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
            7 => {
                let (at, n) = self.block(len, rng);
                data.drain(at..at + n);
            }
            8 => {
                let at = self.offset(len + 1, rng).min(len);
                let n = rng.random_range(1..=32);
                let fill: Vec<u8> = if rng.random_bool(0.5) {
                    (0..n).map(|_| rng.random()).collect()
                } else {
                    vec![rng.random(); n]
                };
                data.splice(at..at, fill);
            }
            9 => {
                let (at, n) = self.block(len, rng);
                let copy = data[at..at + n].to_vec();
                let to = self.offset(len + 1, rng).min(len);
                data.splice(to..to, copy);
            }
            10 => {
                let at = self.offset(len, rng);
                data.truncate(at);
            }
            11 => {
                // Splice: this input's head with another seed's tail.
                let other = &self.seeds[rng.random_range(0..self.seeds.len())];
                if !other.is_empty() {
                    let cut = self.offset(len, rng);
                    let from = rng.random_range(0..other.len());
                    data.truncate(cut);
                    data.extend_from_slice(&other[from..]);
                }
            }
            12 => {
                // Overwrite a block with bytes from another seed.
                let other = &self.seeds[rng.random_range(0..self.seeds.len())];
                if !other.is_empty() {
                    let (at, n) = self.block(len, rng);
                    let from = rng.random_range(0..other.len());
                    let n = n.min(other.len() - from);
                    data[at..at + n].copy_from_slice(&other[from..from + n]);
                }
            }
            _ => {
                // A u32 that names (about) the bytes left after it: a consistent-looking length.
                let at = self.offset(len, rng) & !3;
                if at + 4 <= len {
                    let left = (len - at - 4) as u32;
                    let v = left.wrapping_add(rng.random_range(0..3)).wrapping_sub(1);
                    data[at..at + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
        }
    }

    fn text_edit(&self, data: &mut Vec<u8>, rng: &mut StdRng) {
        let lines: Vec<usize> = std::iter::once(0)
            .chain(
                data.iter()
                    .enumerate()
                    .filter(|(_, b)| **b == b'\n')
                    .map(|(i, _)| i + 1),
            )
            .filter(|i| *i < data.len())
            .collect();
        let line_at = |i: usize| -> (usize, usize) {
            let start = lines[i];
            let end = data[start..]
                .iter()
                .position(|b| *b == b'\n')
                .map_or(data.len(), |p| start + p + 1);
            (start, end)
        };
        match rng.random_range(0..6) {
            0 => {
                // Replace a number with an edge value.
                let digits: Vec<usize> = data
                    .iter()
                    .enumerate()
                    .filter(|(_, b)| b.is_ascii_digit())
                    .map(|(i, _)| i)
                    .collect();
                if let Some(&at) = digits.get(rng.random_range(0..digits.len().max(1))) {
                    let mut start = at;
                    while start > 0 && is_number_byte(data[start - 1]) {
                        start -= 1;
                    }
                    let mut end = at;
                    while end < data.len() && is_number_byte(data[end]) {
                        end += 1;
                    }
                    let token = TEXT_TOKENS[rng.random_range(0..16)];
                    data.splice(start..end, token.bytes());
                }
            }
            1 if !lines.is_empty() => {
                let (s, e) = line_at(rng.random_range(0..lines.len()));
                data.drain(s..e);
            }
            2 if !lines.is_empty() => {
                let (s, e) = line_at(rng.random_range(0..lines.len()));
                let copy = data[s..e].to_vec();
                let (to, _) = line_at(rng.random_range(0..lines.len()));
                data.splice(to..to, copy);
            }
            3 => {
                let at = rng.random_range(0..=data.len());
                let token = TEXT_TOKENS[rng.random_range(0..TEXT_TOKENS.len())];
                data.splice(at..at, token.bytes());
            }
            4 => {
                // Deep nesting (parser recursion limits).
                let at = rng.random_range(0..=data.len());
                let depth = rng.random_range(16..4096);
                let open = if rng.random_bool(0.5) { "[" } else { "{a: " };
                data.splice(at..at, open.repeat(depth).into_bytes());
            }
            _ => {
                // A long token (huge strings, numbers with many digits).
                let at = rng.random_range(0..=data.len());
                let n = rng.random_range(64..65536);
                let b = [b'9', b'a', b' ', b'0'][rng.random_range(0..4)];
                data.splice(at..at, std::iter::repeat_n(b, n));
            }
        }
    }
}

fn is_number_byte(b: u8) -> bool {
    b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'+' | b'e' | b'E')
}

/// Writes `bytes` at `at`, clipped to the data.
fn put(data: &mut [u8], at: usize, bytes: &[u8]) {
    let n = bytes.len().min(data.len().saturating_sub(at));
    data[at..at + n].copy_from_slice(&bytes[..n]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn cases_are_a_function_of_the_rng_and_differ_from_the_seed() {
        let seeds = vec![b"a: 1\nb: [2, 3]\n".to_vec(), vec![0u8; 64]];
        let m = Mutator::new(&seeds, InputKind::Text, None);
        let a: Vec<Vec<u8>> = (0..50)
            .map(|i| m.case(&mut StdRng::seed_from_u64(i)))
            .collect();
        let b: Vec<Vec<u8>> = (0..50)
            .map(|i| m.case(&mut StdRng::seed_from_u64(i)))
            .collect();
        assert_eq!(a, b);
        let changed = a.iter().filter(|c| !seeds.contains(c)).count();
        assert!(
            changed >= 45,
            "only {changed} of 50 cases differ from a seed"
        );
    }

    #[test]
    fn focus_puts_most_edits_near_the_ends_of_large_seeds() {
        let seeds = vec![vec![0u8; 100_000]];
        let m = Mutator::new(&seeds, InputKind::Binary, Some(256));
        let mut rng = StdRng::seed_from_u64(7);
        let near = (0..1000)
            .filter(|_| {
                let at = m.offset(100_000, &mut rng);
                !(256..100_000 - 256).contains(&at)
            })
            .count();
        assert!(near > 700, "{near} of 1000 offsets near the ends");
    }
}
