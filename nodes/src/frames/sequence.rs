//! Image sequences as cameras write them: one file per frame, numbered in the name
//! (`shot_000123.tif`, `C001H001S0001000123.png`). Orders the files by that number (not
//! by name: `img_9` comes before `img_10`), finds duplicates and gaps, and pairs the two
//! cameras' frames, allowing for triggers that differ by whole frames.
//!
//! Pure functions over names, so every rule is tested without images.

use std::collections::BTreeMap;

/// One camera's frames in order: (frame number, file name).
pub type Sequence = Vec<(u64, String)>;

/// The frame number of a file: the last run of decimal digits in its name, directory
/// and extension left out (`rec/left/cam1_000123.tif` → 123). `None` when the name has
/// no digits or the number does not fit in 64 bits.
pub fn frame_number(name: &str) -> Option<u64> {
    let file = name.rsplit('/').next().unwrap_or(name);
    let stem = match file.rfind('.') {
        Some(dot) if dot > 0 => &file[..dot],
        _ => file,
    };
    let bytes = stem.as_bytes();
    let end = bytes.iter().rposition(|b| b.is_ascii_digit())? + 1;
    let start = bytes[..end]
        .iter()
        .rposition(|b| !b.is_ascii_digit())
        .map_or(0, |k| k + 1);
    stem[start..end].parse().ok()
}

/// Orders one camera's image names by frame number. Errors: a name without a number,
/// two files with the same number (both named), or a gap in the numbers (the missing
/// numbers, up to ten, and how many). `camera` names the camera in messages.
///
/// The numbers come from `names` as they are (not from where a name leads on disk, which
/// for a linked file is its target's name); `show` says what to call a file in messages.
pub fn order(
    camera: &str,
    names: &[String],
    show: impl Fn(&str) -> String,
) -> Result<Sequence, String> {
    let mut by_number: BTreeMap<u64, &String> = BTreeMap::new();
    for name in names {
        let Some(n) = frame_number(name) else {
            return Err(format!(
                "{camera} camera: {} has no frame number in its name (frames are ordered by \
                 the last number in the file name, which must fit in 64 bits)",
                show(name)
            ));
        };
        if let Some(first) = by_number.insert(n, name) {
            return Err(format!(
                "{camera} camera: {} and {} are both frame {n}",
                show(first),
                show(name)
            ));
        }
    }
    let seq: Sequence = by_number.into_iter().map(|(n, s)| (n, s.clone())).collect();
    let missing: Vec<u64> = seq
        .windows(2)
        .flat_map(|w| (w[0].0 + 1)..w[1].0)
        .take(11)
        .collect();
    if !missing.is_empty() {
        let total: u64 = seq.windows(2).map(|w| w[1].0 - w[0].0 - 1).sum();
        let shown: Vec<String> = missing.iter().take(10).map(u64::to_string).collect();
        let after = seq
            .windows(2)
            .find(|w| w[1].0 > w[0].0 + 1)
            .map(|w| show(&w[0].1))
            .unwrap_or_default();
        return Err(format!(
            "{camera} camera: {total} frame{} missing between {} and {} (after {after}): {}{}",
            if total == 1 { " is" } else { "s are" },
            seq[0].0,
            seq[seq.len() - 1].0,
            shown.join(", "),
            if total > 10 { ", …" } else { "" }
        ));
    }
    Ok(seq)
}

/// The frame pairs of two ordered sequences: left frame n with right frame
/// n + `right_offset`. With an offset, the |offset| frames at the ends that have no
/// partner are left out (and counted in `trimmed`); otherwise both cameras must hold
/// the same frames, and the first frame that one camera has and the other lacks is
/// the error, naming its file.
pub fn pair(left: &Sequence, right: &Sequence, right_offset: i64) -> Result<Pairing, String> {
    if left.is_empty() || right.is_empty() {
        let side = if left.is_empty() { "left" } else { "right" };
        return Err(format!("the {side} camera has no frames"));
    }
    let shift = |n: u64| i128::from(n) - i128::from(right_offset);
    // Right frames in the left camera's numbering.
    let right_at: BTreeMap<i128, &String> = right.iter().map(|(n, s)| (shift(*n), s)).collect();
    let left_at: BTreeMap<i128, &String> = left.iter().map(|(n, s)| (i128::from(*n), s)).collect();
    let lo = i128::from(left[0].0).max(shift(right[0].0));
    let hi = i128::from(left[left.len() - 1].0).min(shift(right[right.len() - 1].0));
    if lo > hi {
        return Err(format!(
            "the cameras share no frame: left holds frames {}–{}, right {}–{}{}",
            left[0].0,
            left[left.len() - 1].0,
            right[0].0,
            right[right.len() - 1].0,
            offset_note(right_offset)
        ));
    }
    // Frames outside the shared range: allowed only as the offset's ends.
    let outside = |seq: &Sequence, at: &dyn Fn(u64) -> i128| {
        seq.iter()
            .filter(|(n, _)| at(*n) < lo || at(*n) > hi)
            .count()
    };
    let left_out = outside(left, &|n| i128::from(n));
    let right_out = outside(right, &shift);
    let allowed = right_offset.unsigned_abs() as usize;
    for (side, out, seq, at) in [
        (
            "left",
            left_out,
            left,
            &(|n: u64| i128::from(n)) as &dyn Fn(u64) -> i128,
        ),
        ("right", right_out, right, &shift as &dyn Fn(u64) -> i128),
    ] {
        if out > allowed {
            let first = seq
                .iter()
                .find(|(n, _)| at(*n) < lo || at(*n) > hi)
                .map(|(n, s)| format!("frame {n}, {s}"))
                .unwrap_or_default();
            let other = if side == "left" { "right" } else { "left" };
            return Err(format!(
                "the {side} camera has {} frames, the {other} {}: {out} {side} frame{} ha{} no \
                 partner (first: {first}){}",
                seq.len(),
                if side == "left" {
                    right.len()
                } else {
                    left.len()
                },
                if out == 1 { "" } else { "s" },
                if out == 1 { "s" } else { "ve" },
                offset_note(right_offset)
            ));
        }
    }
    let mut pairs = Vec::new();
    for k in lo..=hi {
        let (l, r) = (left_at.get(&k), right_at.get(&k));
        match (l, r) {
            (Some(l), Some(r)) => pairs.push(((*l).clone(), (*r).clone())),
            // Unreachable after `order` (no gaps inside a camera), kept for callers
            // that pair unordered input.
            (Some(l), None) => {
                return Err(format!(
                    "frame {k} is {l} in the left camera but missing in the right{}",
                    offset_note(right_offset)
                ));
            }
            (None, Some(r)) => {
                return Err(format!(
                    "frame {} is {r} in the right camera but missing in the left{}",
                    k + i128::from(right_offset),
                    offset_note(right_offset)
                ));
            }
            (None, None) => {
                return Err(format!("frame {k} is missing in both cameras"));
            }
        }
    }
    let first_left = u64::try_from(lo).map_err(|_| "frame numbers out of range".to_string())?;
    Ok(Pairing {
        pairs,
        first_left,
        trimmed: [left_out, right_out],
    })
}

/// What [`pair`] found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pairing {
    /// (left file, right file) in frame order.
    pub pairs: Vec<(String, String)>,
    /// The left frame number of the first pair.
    pub first_left: u64,
    /// Frames left out at the ends for the offset: left, right.
    pub trimmed: [usize; 2],
}

fn offset_note(offset: i64) -> String {
    if offset == 0 {
        " (if the cameras' triggers differ by whole frames, set `right_offset_frames`)".into()
    } else {
        format!(" (with right_offset_frames = {offset})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn numbers_come_from_the_last_digits_of_the_file_stem() {
        assert_eq!(frame_number("rec/left/cam1_000123.tif"), Some(123));
        assert_eq!(frame_number("C001H001S0001000017.png"), Some(1000017));
        assert_eq!(frame_number("7/frame.png"), None);
        assert_eq!(frame_number("frame_12.v2.png"), Some(2));
        assert_eq!(frame_number("12"), Some(12));
        assert_eq!(frame_number(".png"), None);
        assert_eq!(frame_number("x99999999999999999999999.png"), None);
    }

    #[test]
    fn order_is_numeric_and_reports_duplicates_and_gaps() {
        let seq = order(
            "left",
            &names(&["img_10.png", "img_9.png", "img_11.png"]),
            str::to_string,
        )
        .unwrap();
        let order_: Vec<u64> = seq.iter().map(|p| p.0).collect();
        assert_eq!(order_, vec![9, 10, 11]);
        let e = order("left", &names(&["a_1.png", "a_01.tif"]), |n| {
            format!("rec/{n}")
        })
        .unwrap_err();
        assert_eq!(
            e,
            "left camera: rec/a_1.png and rec/a_01.tif are both frame 1"
        );
        let e = order(
            "right",
            &names(&["f1.png", "f2.png", "f5.png", "f6.png"]),
            str::to_string,
        )
        .unwrap_err();
        assert_eq!(
            e,
            "right camera: 2 frames are missing between 1 and 6 (after f2.png): 3, 4"
        );
        let many: Vec<String> = [0u32, 30].iter().map(|n| format!("f{n}.png")).collect();
        let e = order("left", &many, str::to_string).unwrap_err();
        assert!(e.contains("29 frames are missing"), "{e}");
        assert!(e.ends_with("1, 2, 3, 4, 5, 6, 7, 8, 9, 10, …"), "{e}");
        let e = order("left", &names(&["notes.png"]), str::to_string).unwrap_err();
        assert!(e.contains("notes.png has no frame number"), "{e}");
    }

    fn seq(range: std::ops::RangeInclusive<u64>, prefix: &str) -> Sequence {
        range.map(|n| (n, format!("{prefix}{n}.png"))).collect()
    }

    #[test]
    fn pairs_by_number_with_and_without_an_offset() {
        let p = pair(&seq(1..=4, "l"), &seq(1..=4, "r"), 0).unwrap();
        assert_eq!(p.pairs[0], ("l1.png".into(), "r1.png".into()));
        assert_eq!((p.pairs.len(), p.first_left, p.trimmed), (4, 1, [0, 0]));
        // The right camera fired two frames late: right 3 is left 1.
        let p = pair(&seq(1..=10, "l"), &seq(1..=10, "r"), 2).unwrap();
        assert_eq!(p.pairs.len(), 8);
        assert_eq!(p.pairs[0], ("l1.png".into(), "r3.png".into()));
        assert_eq!(p.pairs[7], ("l8.png".into(), "r10.png".into()));
        assert_eq!((p.first_left, p.trimmed), (1, [2, 2]));
        // A negative offset: right 1 is left 3.
        let p = pair(&seq(1..=10, "l"), &seq(1..=10, "r"), -2).unwrap();
        assert_eq!(p.pairs[0], ("l3.png".into(), "r1.png".into()));
        assert_eq!(p.first_left, 3);
    }

    #[test]
    fn unequal_cameras_are_refused_naming_the_first_unpaired_frame() {
        let e = pair(&seq(1..=5, "l"), &seq(1..=4, "r"), 0).unwrap_err();
        assert!(
            e.starts_with(
                "the left camera has 5 frames, the right 4: 1 left frame has no partner (first: frame 5, l5.png)"
            ),
            "{e}"
        );
        assert!(e.contains("set `right_offset_frames`"), "{e}");
        // More unpaired frames than the offset explains.
        let e = pair(&seq(1..=10, "l"), &seq(4..=10, "r"), 1).unwrap_err();
        assert!(
            e.contains("3 left frames have no partner (first: frame 1, l1.png)"),
            "{e}"
        );
        assert!(e.contains("with right_offset_frames = 1"), "{e}");
        let e = pair(&seq(1..=3, "l"), &seq(20..=23, "r"), 0).unwrap_err();
        assert!(
            e.starts_with("the cameras share no frame: left holds frames 1–3, right 20–23"),
            "{e}"
        );
        assert_eq!(
            pair(&Vec::new(), &seq(1..=2, "r"), 0).unwrap_err(),
            "the left camera has no frames"
        );
    }

    #[test]
    fn a_frame_missing_inside_one_camera_is_named() {
        let mut right = seq(1..=5, "r");
        right.remove(2);
        let e = pair(&seq(1..=5, "l"), &right, 0).unwrap_err();
        assert!(
            e.starts_with("frame 3 is l3.png in the left camera but missing in the right"),
            "{e}"
        );
    }
}
