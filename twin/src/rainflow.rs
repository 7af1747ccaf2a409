//! Rainflow cycle counting after ASTM E1049-85 (reapproved 2011/2017), section 5.4.4
//! (MODEL.md 3.7, "Rainflow counting").
//!
//! Used on the simulated ball-screw force history (Eq. 17) and on the pump pressure history
//! (Eq. 18). The procedure is the standard's three-point rule with the starting-point rule:
//!
//! 1. [`reversals`] reduces the series to turning points (peaks and valleys).
//! 2. [`count_cycles`] walks the turning points with a stack (ASTM E1049-85 5.4.4, steps 1
//!    to 6). With `X` the range of the two most recent points and `Y` the range before it:
//!    if `X < Y` read the next point (step 3a); otherwise, if `Y` contains the starting point,
//!    count `Y` as one half cycle and drop its first point (step 5), else count `Y` as one
//!    full cycle and drop its peak and valley (step 4). At the end of the series the ranges
//!    left on the stack are counted as half cycles (step 6).
//!
//! Step numbers follow the enumeration of the rainflow rules in 5.4.4.
//!
//! # Conventions (deliberately identical to the PyPI `rainflow` package, version 3.x)
//!
//! * **Reversal detection.** A point is a reversal where the first difference changes sign.
//!   The first and the last sample are always reversals, because the derivative before
//!   (after) them is undefined. A plateau (equal consecutive samples) is collapsed: the
//!   reversal is reported at the *last* sample of the plateau, and a plateau that does not
//!   change the direction of travel produces no reversal. This is the convention discussed
//!   in `iamlikeme/rainflow` issue #4: older versions of that package did not treat the first
//!   and last points as reversals, which is why they did not reproduce the ASTM example
//!   unless the series was padded. With the present convention the *unpadded* ASTM series
//!   `-2, 1, -3, 5, -1, 3, -4, 4, -2` reproduces the standard's Fig. 6 result, and a series
//!   padded with a leading and a trailing value gives that result plus one half cycle for
//!   each padding leg (see the tests).
//! * **Degenerate series.** One sample gives one reversal and no cycle. A constant series of
//!   two or more samples gives two reversals (first and last sample) and one half cycle of
//!   range 0, as the package does; such a cycle carries no fatigue damage.
//! * **Residue.** In the three-point method with the starting-point rule, every half cycle
//!   (the ones counted by step 5 while the stack still holds the starting point and the ones
//!   left over at the end, step 6) is a leg of the residue of the equivalent four-point method
//!   (checked against a four-point implementation on random data while writing this module).
//!   [`ResiduePolicy`] therefore applies to *all* half cycles: counted as half cycles (ASTM,
//!   the default), as full cycles (conservative; what a repeated duty cycle would close at
//!   most), or discarded (closed cycles only).
//! * **Indices.** [`Cycle::i_start`] and [`Cycle::i_end`] index the *original* series (not the
//!   reversal list), with `i_start < i_end`.
//!
//! Only finite numbers are accepted; [`count_cycles`] never panics and returns a
//! [`RainflowError`] naming the offending sample. Range and mean are computed as
//! `|x1 - x2|` and `x1/2 + x2/2`; for finite inputs of extreme magnitude the range may
//! overflow to `+inf` but is never NaN.

use serde::{Deserialize, Serialize};

/// One counted cycle or half cycle (ASTM E1049-85 5.4.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cycle {
    /// Range `|x(i_end) - x(i_start)|`, in the unit of the series (N for force, Pa for pressure).
    pub range: f64,
    /// Mean `(x(i_start) + x(i_end)) / 2`, in the unit of the series.
    pub mean: f64,
    /// 0.5 for a half cycle, 1.0 for a full cycle (a residue half cycle counted under
    /// [`ResiduePolicy::FullCycles`] also has 1.0).
    pub count: f64,
    /// Index into the original series of the first reversal of the range.
    pub i_start: usize,
    /// Index into the original series of the second reversal of the range.
    pub i_end: usize,
}

impl Cycle {
    /// Amplitude, half the range.
    pub fn amplitude(&self) -> f64 {
        0.5 * self.range
    }

    /// `true` for a half cycle (count 0.5).
    pub fn is_half(&self) -> bool {
        self.count < 1.0
    }
}

/// How the residue (the half cycles of ASTM E1049-85 5.4.4, steps 5 and 6) is counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ResiduePolicy {
    /// ASTM E1049-85: each residue range counts as one half cycle (count 0.5).
    #[default]
    HalfCycles,
    /// Each residue range counts as one full cycle (count 1.0). Conservative: an upper
    /// bound on what repeating the history would close.
    FullCycles,
    /// Residue ranges are dropped; only closed (full) cycles are returned.
    Discard,
}

/// Errors of rainflow counting and series parsing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RainflowError {
    /// The series has no sample.
    #[error("empty series: at least one sample is required")]
    Empty,
    /// A sample is NaN or infinite.
    #[error("non-finite value {value} at index {index} of the series")]
    NonFinite {
        /// 0-based index of the sample.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A sample so large that a range (the difference of two samples) would overflow.
    #[error("value {value:e} at index {index} of the series is beyond +-{limit:e}: the range of two such values would overflow (rescale the series)")]
    TooLarge {
        /// 0-based index of the sample.
        index: usize,
        /// The offending value.
        value: f64,
        /// [`MAX_ABS_VALUE`].
        limit: f64,
    },
    /// A line of text could not be read as a number.
    #[error("line {line}: cannot read {text:?}: {reason}")]
    Parse {
        /// 1-based line number in the input text.
        line: usize,
        /// The offending text (the whole line, or the CSV field).
        text: String,
        /// Why it was rejected.
        reason: String,
    },
    /// The requested CSV column is not in the header row.
    #[error("unknown column {name:?}; available columns: {list}", list = .available.join(", "))]
    UnknownColumn {
        /// The requested column name.
        name: String,
        /// The column names found in the header row.
        available: Vec<String>,
    },
    /// A column was requested but the text has no header row.
    #[error("no CSV header row found (column {name:?} requested)")]
    MissingHeader {
        /// The requested column name.
        name: String,
    },
}

/// `true` when `a` and `b` have strictly opposite signs (zero counts as no sign).
fn opposite_signs(a: f64, b: f64) -> bool {
    (a > 0.0 && b < 0.0) || (a < 0.0 && b > 0.0)
}

/// Turning points (peaks and valleys) of `series` as `(index, value)`: the reversals of
/// ASTM E1049-85 section 3 (terminology: peak, valley, reversal), the input of the 5.4.4
/// rainflow rules (step 1, "read the next peak or valley").
///
/// The first and last samples are always included (for a series of two or more samples both
/// appear, even if equal). Plateaus are collapsed to one reversal reported at the last
/// sample of the plateau. Non-finite samples are not rejected here (comparisons with NaN
/// are false, so a NaN never becomes an interior reversal); [`count_cycles`] validates first.
pub fn reversals(series: &[f64]) -> Vec<(usize, f64)> {
    let n = series.len();
    let mut out = Vec::new();
    let (first, second) = match series {
        [] => return out,
        [only] => {
            out.push((0, *only));
            return out;
        }
        [a, b, ..] => (*a, *b),
    };
    out.push((0, first));
    // `x` is the current candidate turning value; `d_last` the last non-zero difference
    // (zero only while the series is still on its initial plateau).
    let mut x = second;
    let mut d_last = second - first;
    for (j, &x_next) in series.iter().enumerate().skip(2) {
        if x_next == x {
            continue;
        }
        let d_next = x_next - x;
        if opposite_signs(d_last, d_next) {
            out.push((j - 1, x));
        }
        x = x_next;
        d_last = d_next;
    }
    out.push((n - 1, series[n - 1]));
    out
}

/// Number of reversals of `series` (length of [`reversals`]).
///
/// Under [`ResiduePolicy::HalfCycles`] the cycles of a non-empty series satisfy
/// `sum(2 * count) == total_reversals(series) - 1`: every leg between consecutive
/// reversals is counted exactly once as half a cycle.
pub fn total_reversals(series: &[f64]) -> usize {
    reversals(series).len()
}

/// Sum of the cycle counts (full cycles 1.0, half cycles 0.5).
pub fn total_cycles(cycles: &[Cycle]) -> f64 {
    cycles.iter().map(|c| c.count).sum()
}

/// Largest magnitude of a sample: half the largest `f64`, so that every range (a difference
/// of two samples) is finite.
pub const MAX_ABS_VALUE: f64 = f64::MAX / 2.0;

/// Check that the series is non-empty, finite and within +-[`MAX_ABS_VALUE`].
pub fn validate_series(series: &[f64]) -> Result<(), RainflowError> {
    if series.is_empty() {
        return Err(RainflowError::Empty);
    }
    if let Some(index) = series.iter().position(|v| !v.is_finite()) {
        return Err(RainflowError::NonFinite {
            index,
            value: series[index],
        });
    }
    match series.iter().position(|v| v.abs() > MAX_ABS_VALUE) {
        Some(index) => Err(RainflowError::TooLarge {
            index,
            value: series[index],
            limit: MAX_ABS_VALUE,
        }),
        None => Ok(()),
    }
}

fn make_cycle(p1: (usize, f64), p2: (usize, f64), count: f64) -> Cycle {
    Cycle {
        range: (p1.1 - p2.1).abs(),
        mean: 0.5 * p1.1 + 0.5 * p2.1,
        count,
        i_start: p1.0,
        i_end: p2.0,
    }
}

/// Rainflow cycles of `series` by ASTM E1049-85 section 5.4.4 (three-point rule with the
/// starting-point rule), the residue handled per `policy`.
///
/// Cycles are returned in the order they are counted, with the remaining residue (5.4.4
/// step 6) last. Errors: [`RainflowError::Empty`] for an empty series,
/// [`RainflowError::NonFinite`] naming the first NaN/infinite sample,
/// [`RainflowError::TooLarge`] for a sample beyond +-[`MAX_ABS_VALUE`].
pub fn count_cycles(series: &[f64], policy: ResiduePolicy) -> Result<Vec<Cycle>, RainflowError> {
    validate_series(series)?;
    Ok(count_reversals(&reversals(series), policy))
}

/// The counting step of [`count_cycles`] applied to a reversal list already produced by
/// [`reversals`] (ASTM E1049-85 5.4.4, steps 2 to 6). Values are used as given; this is
/// also how to count with a different reversal convention (e.g. interior reversals only).
pub fn count_reversals(points: &[(usize, f64)], policy: ResiduePolicy) -> Vec<Cycle> {
    let half = match policy {
        ResiduePolicy::HalfCycles => Some(0.5),
        ResiduePolicy::FullCycles => Some(1.0),
        ResiduePolicy::Discard => None,
    };
    let mut cycles = Vec::new();
    // Stack of unclosed reversals. Only a stack of exactly three loses its bottom element
    // (the starting point), so `remove(0)` is O(1) here.
    let mut stack: Vec<(usize, f64)> = Vec::with_capacity(16);
    for &point in points {
        stack.push(point);
        while let [.., p1, p2, p3] = stack[..] {
            let x_range = (p3.1 - p2.1).abs();
            let y_range = (p2.1 - p1.1).abs();
            if x_range < y_range {
                break;
            }
            if stack.len() == 3 {
                // Step 5: Y contains the starting point: half cycle, drop its first point.
                if let Some(c) = half {
                    cycles.push(make_cycle(p1, p2, c));
                }
                stack.remove(0);
            } else {
                // Step 4: Y closes: one full cycle, discard its peak and valley.
                cycles.push(make_cycle(p1, p2, 1.0));
                let len = stack.len();
                stack.truncate(len - 3);
                stack.push(p3);
            }
        }
    }
    if let Some(c) = half {
        cycles.extend(stack.windows(2).map(|w| make_cycle(w[0], w[1], c)));
    }
    cycles
}

/// Counts per distinct range, sorted by range (like the package's `count_cycles` without
/// binning): `(range, summed count)`. Ranges are merged only when exactly equal.
pub fn range_counts(cycles: &[Cycle]) -> Vec<(f64, f64)> {
    let mut pairs: Vec<(f64, f64)> = cycles.iter().map(|c| (c.range, c.count)).collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(pairs.len());
    for (r, c) in pairs {
        match out.last_mut() {
            Some(last) if last.0 == r => last.1 += c,
            _ => out.push((r, c)),
        }
    }
    out
}

fn parse_number(field: &str, line: usize, text: &str) -> Result<f64, RainflowError> {
    match field.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(RainflowError::Parse {
            line,
            text: text.to_string(),
            reason: format!("non-finite value {v}"),
        }),
        Err(e) => Err(RainflowError::Parse {
            line,
            text: text.to_string(),
            reason: format!("not a number ({e})"),
        }),
    }
}

/// Strip a trailing `#` comment and surrounding whitespace.
fn strip_comment(line: &str) -> &str {
    match line.find('#') {
        Some(pos) => line[..pos].trim(),
        None => line.trim(),
    }
}

fn unquote(field: &str) -> &str {
    let f = field.trim();
    f.strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .unwrap_or(f)
        .trim()
}

/// Read a series from text (the input format of `evdp rainflow`).
///
/// * `column == None`: one number per line. Blank lines and `#` comments (whole-line or
///   trailing) are ignored.
/// * `column == Some(name)`: CSV. The first non-blank, non-comment line is the header; the
///   delimiter is `,` if the header contains one, else `;`, else a tab. Fields may be
///   double-quoted. The named column is read from every following row.
///
/// Errors name the 1-based line and its text: [`RainflowError::Parse`] for a non-numeric or
/// non-finite value or a short row, [`RainflowError::UnknownColumn`] (listing the available
/// columns), [`RainflowError::MissingHeader`], and [`RainflowError::Empty`] when no number
/// was found.
pub fn parse_series(text: &str, column: Option<&str>) -> Result<Vec<f64>, RainflowError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, raw)| (i + 1, raw, strip_comment(raw)))
        .filter(|(_, _, content)| !content.is_empty());
    let mut out = Vec::new();
    match column {
        None => {
            for (line, raw, content) in lines {
                if content.contains([',', ';', '\t']) {
                    return Err(RainflowError::Parse {
                        line,
                        text: raw.to_string(),
                        reason: "expected one number per line (give a column name to read CSV)"
                            .to_string(),
                    });
                }
                out.push(parse_number(content, line, raw)?);
            }
        }
        Some(name) => {
            let Some((_, _, header)) = lines.next() else {
                return Err(RainflowError::MissingHeader {
                    name: name.to_string(),
                });
            };
            let delim = [',', ';', '\t']
                .into_iter()
                .find(|d| header.contains(*d))
                .unwrap_or(',');
            let available: Vec<String> = header
                .split(delim)
                .map(|f| unquote(f).to_string())
                .collect();
            let Some(col) = available.iter().position(|h| h == name.trim()) else {
                return Err(RainflowError::UnknownColumn {
                    name: name.to_string(),
                    available,
                });
            };
            for (line, raw, content) in lines {
                let fields: Vec<&str> = content.split(delim).collect();
                let Some(field) = fields.get(col) else {
                    return Err(RainflowError::Parse {
                        line,
                        text: raw.to_string(),
                        reason: format!(
                            "row has {} field(s), column {name:?} is field {}",
                            fields.len(),
                            col + 1
                        ),
                    });
                };
                let f = unquote(field);
                out.push(parse_number(f, line, f)?);
            }
        }
    }
    if out.is_empty() {
        return Err(RainflowError::Empty);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    // [rainflow_test_vector] of reference-components.toml (ASTM E1049-85 Fig. 6).
    const ASTM: [f64; 9] = [-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0];
    const ASTM_RANGE_COUNT: [(f64, f64); 5] =
        [(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)];
    const PADDED: [f64; 11] = [0.0, -2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0, 0.0];
    const PADDED_FULL: [(f64, f64); 1] = [(4.0, 1.0)];
    const PADDED_HALF: [(f64, f64); 6] = [
        (3.0, -0.5),
        (4.0, -1.0),
        (8.0, 1.0),
        (6.0, 1.0),
        (8.0, 0.0),
        (9.0, 0.5),
    ];

    fn sorted_pairs(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        v
    }

    fn range_mean(cycles: &[Cycle], full: bool) -> Vec<(f64, f64)> {
        sorted_pairs(
            cycles
                .iter()
                .filter(|c| c.is_half() != full)
                .map(|c| (c.range, c.mean))
                .collect(),
        )
    }

    #[test]
    fn astm_example_range_counts() {
        let cycles = count_cycles(&ASTM, ResiduePolicy::HalfCycles).unwrap();
        assert_eq!(range_counts(&cycles), ASTM_RANGE_COUNT.to_vec());
        assert_eq!(total_cycles(&cycles), 4.0);
        for c in &cycles {
            assert!(c.i_start < c.i_end);
            assert_eq!(c.range, (ASTM[c.i_start] - ASTM[c.i_end]).abs());
        }
    }

    #[test]
    fn astm_example_range_mean_pairs_unpadded() {
        // With first/last points as reversals the unpadded series gives exactly the
        // (range, mean) pairs the TOML lists for the padded series.
        let cycles = count_cycles(&ASTM, ResiduePolicy::HalfCycles).unwrap();
        assert_eq!(range_mean(&cycles, true), PADDED_FULL.to_vec());
        assert_eq!(
            range_mean(&cycles, false),
            sorted_pairs(PADDED_HALF.to_vec())
        );
    }

    #[test]
    fn astm_example_padded() {
        // The padded series: the TOML's full cycle and half cycles, plus one half cycle for
        // each padding leg (0 -> -2 and -2 -> 0: range 2, mean -1). The TOML's source counts
        // with interior reversals only (the first and last sample are not reversals, the
        // pre-3.0 `rainflow` convention of issue #4), which drops those two legs.
        let cycles = count_cycles(&PADDED, ResiduePolicy::HalfCycles).unwrap();
        assert_eq!(range_mean(&cycles, true), PADDED_FULL.to_vec());
        let mut expected_half = PADDED_HALF.to_vec();
        expected_half.extend([(2.0, -1.0), (2.0, -1.0)]);
        assert_eq!(range_mean(&cycles, false), sorted_pairs(expected_half));
        // The padding legs are exactly the first and last legs of the series.
        let pad: Vec<_> = cycles
            .iter()
            .filter(|c| c.range == 2.0)
            .map(|c| (c.i_start, c.i_end))
            .collect();
        assert_eq!(pad, vec![(0, 1), (9, 10)]);
        // Counting the interior reversals only reproduces the TOML list exactly.
        let rev = reversals(&PADDED);
        let interior = &rev[1..rev.len() - 1];
        let cycles = count_reversals(interior, ResiduePolicy::HalfCycles);
        assert_eq!(range_mean(&cycles, true), PADDED_FULL.to_vec());
        assert_eq!(
            range_mean(&cycles, false),
            sorted_pairs(PADDED_HALF.to_vec())
        );
        assert_eq!(total_cycles(&cycles), 4.0);
    }

    #[test]
    fn residue_policies() {
        let full = count_cycles(&ASTM, ResiduePolicy::FullCycles).unwrap();
        assert_eq!(full.len(), 7);
        assert!(full.iter().all(|c| c.count == 1.0));
        let discard = count_cycles(&ASTM, ResiduePolicy::Discard).unwrap();
        assert_eq!(discard.len(), 1);
        assert_eq!((discard[0].range, discard[0].mean), (4.0, 1.0));
        assert_eq!((discard[0].i_start, discard[0].i_end), (4, 5));
    }

    #[test]
    fn reversal_conventions() {
        assert!(reversals(&[]).is_empty());
        assert_eq!(reversals(&[3.0]), vec![(0, 3.0)]);
        assert_eq!(reversals(&[1.0, 1.0]), vec![(0, 1.0), (1, 1.0)]);
        assert_eq!(reversals(&[5.0, 5.0, 5.0]), vec![(0, 5.0), (2, 5.0)]);
        // no reversal on a monotone ramp or a plateau that keeps direction
        assert_eq!(reversals(&[0.0, 1.0, 1.0, 2.0]), vec![(0, 0.0), (3, 2.0)]);
        // interior plateau: reported at its last sample
        assert_eq!(
            reversals(&[0.0, 1.0, 1.0, 1.0, 0.0]),
            vec![(0, 0.0), (3, 1.0), (4, 0.0)]
        );
        // initial plateau
        assert_eq!(
            reversals(&[0.0, 0.0, 1.0, 0.0]),
            vec![(0, 0.0), (2, 1.0), (3, 0.0)]
        );
        // trailing plateau: last sample
        assert_eq!(
            reversals(&[0.0, 1.0, 0.0, 0.0]),
            vec![(0, 0.0), (1, 1.0), (3, 0.0)]
        );
        // tiny differences whose product underflows are still reversals
        let t = [0.0, 1e-200, 0.0];
        assert_eq!(reversals(&t).len(), 3);
    }

    #[test]
    fn degenerate_series() {
        assert_eq!(
            count_cycles(&[1.0], ResiduePolicy::HalfCycles).unwrap(),
            vec![]
        );
        let c = count_cycles(&[2.0, 2.0, 2.0], ResiduePolicy::HalfCycles).unwrap();
        assert_eq!(c.len(), 1);
        assert_eq!((c[0].range, c[0].mean, c[0].count), (0.0, 2.0, 0.5));
        assert_eq!((c[0].i_start, c[0].i_end), (0, 2));
    }

    #[test]
    fn bad_input_errors() {
        assert_eq!(
            count_cycles(&[], ResiduePolicy::HalfCycles),
            Err(RainflowError::Empty)
        );
        match count_cycles(&[1.0, f64::NAN, 2.0], ResiduePolicy::HalfCycles) {
            Err(RainflowError::NonFinite { index: 1, value }) => assert!(value.is_nan()),
            other => panic!("unexpected {other:?}"),
        }
        assert!(matches!(
            count_cycles(&[1.0, 2.0, f64::NEG_INFINITY], ResiduePolicy::Discard),
            Err(RainflowError::NonFinite { index: 2, .. })
        ));
        let e = count_cycles(&[0.0, f64::INFINITY], ResiduePolicy::HalfCycles).unwrap_err();
        assert!(e.to_string().contains("index 1"), "{e}");
    }

    #[test]
    fn parse_plain() {
        let text = "# force history\n1.5\n\n  -2e3  \n3 # trailing comment\n";
        assert_eq!(parse_series(text, None).unwrap(), vec![1.5, -2000.0, 3.0]);
    }

    #[test]
    fn parse_plain_errors() {
        assert_eq!(parse_series("", None), Err(RainflowError::Empty));
        assert_eq!(parse_series("# only\n\n", None), Err(RainflowError::Empty));
        match parse_series("1\n2\nabc\n", None) {
            Err(RainflowError::Parse { line, text, .. }) => {
                assert_eq!(line, 3);
                assert_eq!(text, "abc");
            }
            other => panic!("unexpected {other:?}"),
        }
        match parse_series("1\nNaN\n", None) {
            Err(e @ RainflowError::Parse { line: 2, .. }) => {
                let msg = e.to_string();
                assert!(msg.contains("line 2") && msg.contains("NaN"), "{msg}");
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(matches!(
            parse_series("1\ninf\n", None),
            Err(RainflowError::Parse { line: 2, .. })
        ));
        assert!(matches!(
            parse_series("t,f\n0,1\n", None),
            Err(RainflowError::Parse { line: 1, .. })
        ));
    }

    #[test]
    fn parse_csv() {
        let text = "# log\ntime_s,\"force_n\",pos_m\n0,1.0,0\n0.1,-2.5,0.01\n\n0.2,3,0.02\n";
        assert_eq!(
            parse_series(text, Some("force_n")).unwrap(),
            vec![1.0, -2.5, 3.0]
        );
        assert_eq!(
            parse_series("a;b\n1;2\n3;4\n", Some("b")).unwrap(),
            vec![2.0, 4.0]
        );
        assert_eq!(parse_series("a\tb\n1\t2\n", Some("a")).unwrap(), vec![1.0]);
        assert_eq!(parse_series("a,b\n5,6\n", Some("a")).unwrap(), vec![5.0]);
    }

    #[test]
    fn parse_csv_errors() {
        match parse_series("a,b\n1,2\n", Some("force")) {
            Err(e @ RainflowError::UnknownColumn { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains("\"force\"") && msg.contains("a, b"), "{msg}");
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(matches!(
            parse_series("", Some("a")),
            Err(RainflowError::MissingHeader { .. })
        ));
        assert_eq!(parse_series("a,b\n", Some("a")), Err(RainflowError::Empty));
        match parse_series("a,b\n1,2\n3\n", Some("b")) {
            Err(RainflowError::Parse { line: 3, text, .. }) => assert_eq!(text, "3"),
            other => panic!("unexpected {other:?}"),
        }
        match parse_series("a,b\n1,2\n3,x\n", Some("b")) {
            Err(RainflowError::Parse { line: 3, text, .. }) => assert_eq!(text, "x"),
            other => panic!("unexpected {other:?}"),
        }
        assert!(matches!(
            parse_series("a,b\n1,nan\n", Some("b")),
            Err(RainflowError::Parse { line: 2, .. })
        ));
    }

    #[test]
    fn cycle_serde_and_policy_names() {
        let c = Cycle {
            range: 2.0,
            mean: 1.0,
            count: 0.5,
            i_start: 0,
            i_end: 3,
        };
        let s = serde_json::to_string(&c).unwrap();
        let back: Cycle = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        assert_eq!(
            serde_json::to_string(&ResiduePolicy::FullCycles).unwrap(),
            "\"full-cycles\""
        );
        let p: ResiduePolicy = serde_json::from_str("\"half-cycles\"").unwrap();
        assert_eq!(p, ResiduePolicy::HalfCycles);
        assert_eq!(ResiduePolicy::default(), ResiduePolicy::HalfCycles);
    }

    fn finite_series(max_len: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(-1.0e6f64..1.0e6, 1..max_len)
    }

    /// Integer-valued series: many ties and plateaus.
    fn tied_series(max_len: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec((-3i32..=3).prop_map(f64::from), 1..max_len)
    }

    fn any_series() -> impl Strategy<Value = Vec<f64>> {
        prop_oneof![finite_series(300), tied_series(300)]
    }

    proptest! {
        #[test]
        fn half_counts_cover_all_legs(s in any_series()) {
            let cycles = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let twice: f64 = cycles.iter().map(|c| 2.0 * c.count).sum();
            prop_assert_eq!(twice, (total_reversals(&s) - 1) as f64);
        }

        #[test]
        fn policies_agree_on_full_cycles(s in any_series()) {
            let half = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let full = count_cycles(&s, ResiduePolicy::FullCycles).unwrap();
            let disc = count_cycles(&s, ResiduePolicy::Discard).unwrap();
            prop_assert_eq!(half.len(), full.len());
            let n_half = half.iter().filter(|c| c.count == 0.5).count();
            prop_assert_eq!(disc.len(), half.len() - n_half);
            prop_assert!(disc.iter().all(|c| c.count == 1.0));
            for (h, f) in half.iter().zip(&full) {
                prop_assert_eq!((h.range, h.mean, h.i_start, h.i_end),
                                (f.range, f.mean, f.i_start, f.i_end));
                prop_assert_eq!(f.count, 1.0);
            }
        }

        #[test]
        fn shift_moves_means_only(s in tied_series(200), k in -100i32..100) {
            // Integer data: shifted values are exact, so the count is identical.
            let shift = f64::from(k) * 0.5;
            let a = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let t: Vec<f64> = s.iter().map(|v| v + shift).collect();
            let b = count_cycles(&t, ResiduePolicy::HalfCycles).unwrap();
            prop_assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                prop_assert_eq!((x.range, x.count, x.i_start, x.i_end),
                                (y.range, y.count, y.i_start, y.i_end));
                prop_assert_eq!(x.mean + shift, y.mean);
            }
        }

        #[test]
        fn shift_continuous(s in finite_series(200), shift in -1.0e3f64..1.0e3) {
            // Continuous data: equal up to rounding (ties between ranges have probability 0).
            let a = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let t: Vec<f64> = s.iter().map(|v| v + shift).collect();
            let b = count_cycles(&t, ResiduePolicy::HalfCycles).unwrap();
            prop_assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x.range - y.range).abs() <= 1e-9 * (1.0 + x.range));
                prop_assert!((x.mean + shift - y.mean).abs() <= 1e-9 * (1.0 + x.mean.abs()));
                prop_assert_eq!(x.count, y.count);
            }
        }

        #[test]
        fn scaling_scales_ranges(s in any_series(), e in -10i32..10) {
            // Power-of-two factors are exact, so the count is unchanged bit for bit.
            let f = 2f64.powi(e);
            let a = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let t: Vec<f64> = s.iter().map(|v| v * f).collect();
            let b = count_cycles(&t, ResiduePolicy::HalfCycles).unwrap();
            prop_assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                prop_assert_eq!(x.range * f, y.range);
                prop_assert_eq!(x.mean * f, y.mean);
                prop_assert_eq!((x.count, x.i_start, x.i_end), (y.count, y.i_start, y.i_end));
            }
        }

        #[test]
        fn scaling_any_positive_factor(s in finite_series(200), f in 1.0e-3f64..1.0e3) {
            let a = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let t: Vec<f64> = s.iter().map(|v| v * f).collect();
            let b = count_cycles(&t, ResiduePolicy::HalfCycles).unwrap();
            prop_assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x.range * f - y.range).abs() <= 1e-9 * y.range.max(1e-300));
            }
        }

        #[test]
        fn no_panic_no_nan(s in prop::collection::vec(
            prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO, 1..200))
        {
            for policy in [ResiduePolicy::HalfCycles, ResiduePolicy::FullCycles,
                           ResiduePolicy::Discard] {
                // samples beyond +-MAX_ABS_VALUE are refused (their ranges would overflow)
                let Ok(cycles) = count_cycles(&s, policy) else {
                    prop_assert!(s.iter().any(|v| v.abs() > MAX_ABS_VALUE));
                    continue;
                };
                for c in &cycles {
                    prop_assert!(c.range.is_finite(), "range {}", c.range);
                    prop_assert!(!c.range.is_nan() && !c.mean.is_nan());
                    prop_assert!(c.range >= 0.0);
                    prop_assert!(c.i_start < c.i_end && c.i_end < s.len());
                    prop_assert!(c.count == 0.5 || c.count == 1.0);
                }
            }
        }

        #[test]
        fn reversals_alternate(s in any_series()) {
            let r = reversals(&s);
            prop_assert_eq!(r[0].0, 0);
            prop_assert_eq!(r[r.len() - 1].0, s.len() - 1);
            for w in r.windows(2) {
                prop_assert!(w[0].0 < w[1].0);
                prop_assert_eq!(s[w[1].0], w[1].1);
            }
            // interior reversals are strict alternating extrema
            for w in r.windows(3) {
                let (a, b, c) = (w[0].1, w[1].1, w[2].1);
                prop_assert!((b > a && b > c) || (b < a && b < c));
            }
            // cycle ranges never exceed the overall range
            let cycles = count_cycles(&s, ResiduePolicy::HalfCycles).unwrap();
            let lo = s.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let max_range = cycles.iter().map(|c| c.range).fold(0.0, f64::max);
            prop_assert_eq!(max_range, hi - lo);
        }

        #[test]
        fn nan_anywhere_is_error(s in finite_series(50), pos in 0usize..50) {
            let mut s = s;
            let idx = pos % s.len();
            s[idx] = f64::NAN;
            let is_err = matches!(count_cycles(&s, ResiduePolicy::HalfCycles),
                                  Err(RainflowError::NonFinite { index, .. }) if index == idx);
            prop_assert!(is_err);
        }

        #[test]
        fn parse_roundtrip(s in finite_series(100)) {
            let text: String = s.iter().map(|v| format!("{v:?}\n")).collect();
            prop_assert_eq!(parse_series(&text, None).unwrap(), s);
        }

        #[test]
        fn parse_never_panics(text in ".{0,200}", col in proptest::option::of("[a-z,]{0,5}")) {
            let _ = parse_series(&text, col.as_deref());
        }
    }
}
