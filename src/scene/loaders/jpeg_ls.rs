//! A JPEG-LS decoder (ITU-T T.87 | ISO/IEC 14495-1) for one grey-scale image, in safe Rust:
//! DICOM's `.4.80` (lossless) and `.4.81` (near-lossless) pixel data.
//!
//! What it reads: one component of 2 to 16 bits, lossless or near-lossless (NEAR up to
//! T.87's limit), default or preset coding parameters (an LSE marker of type 1), APPn and COM
//! segments skipped. What it refuses, by name: several components (colour), restart intervals,
//! mapping tables (palettes), extended dimensions, a point transform, a height given later by a
//! DNL marker, and any other marker. Every length and value read from the stream is checked
//! before it is used, the image's size is checked against the caller's before any sample is
//! allocated, and a stream that ends early or codes a value out of range is an error, never a
//! panic.
//!
//! The decoding follows T.87 annex A (and CharLS, checked against it on thousands of streams):
//! regular mode with 365 contexts, median edge prediction and bias correction, limited-length
//! Golomb codes; run mode with the J table and run interruption samples; lines padded with the
//! neighbours T.87 prescribes at the edges. Where CharLS departs from T.87 it is followed only
//! for thresholds left at 0 in an LSE segment; for a preset MAXVAL that is not 2^P - 1 this
//! decoder keeps T.87's LIMIT (from ceil(log2(MAXVAL + 1))) and clamping, so such CharLS streams
//! (rare: DICOM encoders write MAXVAL 2^P - 1 or none) may not decode alike.

/// A decoded image: `samples` holds `width × height` values, row by row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JpegLsImage {
    /// Samples per line (X).
    pub width: u32,
    /// Lines (Y).
    pub height: u32,
    /// Bits per sample (P).
    pub precision: u8,
    /// The largest difference allowed from the encoder's input: 0 for lossless.
    pub near: u16,
    /// The samples, line by line, each in 0..=MAXVAL.
    pub samples: Vec<u16>,
}

type Result<T> = std::result::Result<T, String>;

const SOI: u8 = 0xD8;
const EOI: u8 = 0xD9;
const SOF55: u8 = 0xF7;
const LSE: u8 = 0xF8;
const SOS: u8 = 0xDA;
const DRI: u8 = 0xDD;
const DNL: u8 = 0xDC;
const COM: u8 = 0xFE;

/// T.87 A.7.1.1: the order of the run lengths (2^J) as the run index grows.
const J: [u8; 32] =
    [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 9, 10, 11, 12, 13, 14, 15];

/// Regular-mode contexts (T.87 A.3.3: 365 after merging signs).
const CONTEXTS: usize = 365;

/// Preset coding parameters (T.87 C.2.4.1.1), zero where the stream leaves the default.
#[derive(Debug, Clone, Copy, Default)]
struct Preset {
    maxval: u16,
    t1: u16,
    t2: u16,
    t3: u16,
    reset: u16,
}

/// The coding parameters in effect for a scan.
#[derive(Debug, Clone, Copy)]
struct Coding {
    maxval: i32,
    near: i32,
    t1: i32,
    t2: i32,
    t3: i32,
    reset: i32,
    range: i32,
    qbpp: u32,
    limit: u32,
}

impl Coding {
    /// T.87 A.2.1 and C.2.4.1.1.1: RANGE, qbpp, LIMIT and the default thresholds.
    fn new(precision: u8, near: i32, preset: Preset) -> Result<Self> {
        let full = (1i32 << precision) - 1;
        let maxval = if preset.maxval == 0 { full } else { preset.maxval as i32 };
        if maxval < 1 || maxval > full {
            return Err(format!("the preset MAXVAL {maxval} is outside 1..={full} for {precision}-bit samples"));
        }
        let near_limit = 255.min(maxval / 2);
        if near > near_limit {
            return Err(format!("NEAR is {near}, above the largest allowed for MAXVAL {maxval} ({near_limit})"));
        }
        let clamp = |i: i32, j: i32| if i > maxval || i < j { j } else { i };
        let (d1, d2, d3) = if maxval >= 128 {
            let factor = (maxval.min(4095) + 128) / 256;
            // FACTOR * (BASIC_Ti - i - 1) + i + 1 + ... with BASIC_T1..3 = 3, 7, 21.
            let t1 = clamp(factor + 2 + 3 * near, near + 1);
            let t2 = clamp(factor * 4 + 3 + 5 * near, t1);
            (t1, t2, clamp(factor * 17 + 4 + 7 * near, t2))
        } else {
            let factor = 256 / (maxval + 1);
            let t1 = clamp((3 / factor + 3 * near).max(2), near + 1);
            let t2 = clamp((7 / factor + 5 * near).max(3), t1);
            (t1, t2, clamp((21 / factor + 7 * near).max(4), t2))
        };
        let pick = |given: u16, default: i32| if given == 0 { default } else { given as i32 };
        // A threshold the stream leaves at 0 takes its default, computed from the defaults (as
        // CharLS, the encoder behind most DICOM JPEG-LS, does); a given one must lie between the
        // one before it and MAXVAL (T1 above NEAR).
        let (t1, t2, t3) = (pick(preset.t1, d1), pick(preset.t2, d2), pick(preset.t3, d3));
        for (name, given, low) in [("T1", preset.t1, near + 1), ("T2", preset.t2, t1), ("T3", preset.t3, t2)] {
            if given != 0 && !(low..=maxval).contains(&(given as i32)) {
                return Err(format!(
                    "the preset threshold {name} = {given} is outside {low}..={maxval} (T1 = {t1}, T2 = {t2}, T3 = \
                     {t3}, NEAR = {near}, MAXVAL = {maxval})"
                ));
            }
        }
        let reset = pick(preset.reset, 64);
        if reset < 3 || reset > maxval.max(255) {
            return Err(format!("RESET is {reset}, outside 3..={}", maxval.max(255)));
        }
        let range = (maxval + 2 * near) / (2 * near + 1) + 1;
        let bits = |v: i32| 32 - ((v - 1).max(0) as u32).leading_zeros(); // ceil(log2(v))
        let qbpp = bits(range);
        let bpp = bits(maxval + 1).max(2);
        Ok(Self { maxval, near, t1, t2, t3, reset, range, qbpp, limit: 2 * (bpp + bpp.max(8)) })
    }

    /// T.87 A.3.3: one gradient quantized to -4..=4.
    fn quantize(&self, d: i32) -> i32 {
        if d <= -self.t3 {
            -4
        } else if d <= -self.t2 {
            -3
        } else if d <= -self.t1 {
            -2
        } else if d < -self.near {
            -1
        } else if d <= self.near {
            0
        } else if d < self.t1 {
            1
        } else if d < self.t2 {
            2
        } else if d < self.t3 {
            3
        } else {
            4
        }
    }

    /// T.87 A.4.2 and A.7.2.1 (decoder side): the prediction plus a quantized error, reduced
    /// modulo the range and clamped to 0..=MAXVAL.
    fn reconstruct(&self, predicted: i32, error: i32) -> i32 {
        let step = 2 * self.near + 1;
        let mut value = predicted + error * step;
        if value < -self.near {
            value += self.range * step;
        } else if value > self.maxval + self.near {
            value -= self.range * step;
        }
        value.clamp(0, self.maxval)
    }
}

/// A regular-mode context (T.87 A.2.1): error magnitude sum A, bias sum B, correction C, count N.
/// In i64: A sums up to RESET errors of up to RANGE / 2, which preset parameters (RESET and
/// MAXVAL 65535) can push past i32.
#[derive(Debug, Clone, Copy)]
struct Context {
    a: i64,
    b: i64,
    c: i64,
    n: i64,
}

impl Context {
    fn golomb_k(&self) -> u32 {
        let mut k = 0;
        while (self.n << k) < self.a && k < 16 {
            k += 1;
        }
        k
    }

    /// T.87 A.6.1 and A.6.2.
    fn update(&mut self, error: i32, near: i32, reset: i32) {
        let (error, near, reset) = (error as i64, near as i64, reset as i64);
        self.a += error.abs();
        self.b += error * (2 * near + 1);
        if self.n == reset {
            self.a >>= 1;
            self.b >>= 1;
            self.n >>= 1;
        }
        self.n += 1;
        if self.b + self.n <= 0 {
            self.b += self.n;
            if self.b <= -self.n {
                self.b = -self.n + 1;
            }
            if self.c > -128 {
                self.c -= 1;
            }
        } else if self.b > 0 {
            self.b -= self.n;
            if self.b > 0 {
                self.b = 0;
            }
            if self.c < 127 {
                self.c += 1;
            }
        }
    }
}

/// A run-interruption context (T.87 A.7.2): A, N and the count of negative errors Nn.
#[derive(Debug, Clone, Copy)]
struct RunContext {
    a: i64,
    n: i64,
    nn: i64,
    /// 1 when the interruption sample is predicted from Ra (|Ra - Rb| <= NEAR), else 0.
    kind: i64,
}

impl RunContext {
    fn golomb_k(&self) -> u32 {
        let temp = self.a + (self.n >> 1) * self.kind;
        let mut k = 0;
        while (self.n << k) < temp && k < 16 {
            k += 1;
        }
        k
    }

    /// T.87 A.7.2.2: the error from its mapped value (decoder side).
    fn error(&self, mapped: i32, k: u32) -> i32 {
        let temp = mapped + self.kind as i32;
        let map = temp & 1 == 1;
        let magnitude = (temp + map as i32) / 2;
        if (k != 0 || 2 * self.nn >= self.n) == map {
            -magnitude
        } else {
            magnitude
        }
    }

    fn update(&mut self, error: i32, mapped: i32, reset: i32) {
        if error < 0 {
            self.nn += 1;
        }
        self.a += (mapped as i64 + 1 - self.kind) >> 1;
        let reset = reset as i64;
        if self.n == reset {
            self.a >>= 1;
            self.n >>= 1;
            self.nn >>= 1;
        }
        self.n += 1;
    }
}

/// The scan's bits, with T.87's bit stuffing: after a 0xFF byte the next byte carries 7 bits
/// (its top bit is a stuffed 0); a byte after 0xFF with its top bit set is a marker, so the scan
/// ended before the image did.
struct Bits<'a> {
    data: &'a [u8],
    at: usize,
    byte: u32,
    left: u32,
    after_ff: bool,
}

impl<'a> Bits<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0, byte: 0, left: 0, after_ff: false }
    }

    fn bit(&mut self) -> Result<u32> {
        if self.left == 0 {
            let Some(&b) = self.data.get(self.at) else {
                return Err("the scan ends before the image does".into());
            };
            if self.after_ff {
                if b & 0x80 != 0 {
                    return Err(format!("a marker (0xFF{b:02X}) ends the scan before the image does"));
                }
                self.left = 7;
            } else {
                self.left = 8;
            }
            self.byte = b as u32;
            self.after_ff = b == 0xFF;
            self.at += 1;
        }
        self.left -= 1;
        Ok((self.byte >> self.left) & 1)
    }

    fn bits(&mut self, count: u32) -> Result<i32> {
        let mut v = 0i32;
        for _ in 0..count {
            v = (v << 1) | self.bit()? as i32;
        }
        Ok(v)
    }

    /// T.87 A.5.3: a limited-length Golomb code of parameter k; `limit` is LIMIT (regular mode)
    /// or LIMIT - J[RUNindex] - 1 (run interruption).
    fn golomb(&mut self, k: u32, limit: u32, qbpp: u32) -> Result<i32> {
        let escape =
            limit.checked_sub(qbpp + 1).ok_or("LIMIT is below qbpp + 1: the coding parameters are inconsistent")?;
        let mut zeros = 0u32;
        while self.bit()? == 0 {
            zeros += 1;
            if zeros > escape {
                return Err(format!(
                    "a code has more than {escape} leading zeros (LIMIT {limit}): the scan is corrupt"
                ));
            }
        }
        if zeros == escape {
            return Ok(self.bits(qbpp)? + 1);
        }
        Ok(((zeros as i32) << k) + self.bits(k)?)
    }
}

fn u16_at(b: &[u8], at: usize) -> Result<u16> {
    b.get(at..at + 2).map(|s| u16::from_be_bytes([s[0], s[1]])).ok_or_else(|| "a marker segment is cut short".into())
}

/// Decodes a JPEG-LS stream of one component, refusing it before any sample is allocated unless
/// the frame is `expected` (columns, rows) in size.
pub fn decode(stream: &[u8], expected: (u32, u32)) -> Result<JpegLsImage> {
    if stream.len() < 2 || stream[0] != 0xFF || stream[1] != SOI {
        return Err("the stream does not start with a JPEG SOI marker".into());
    }
    let mut at = 2;
    let mut frame: Option<(u8, u32, u32)> = None;
    let mut preset = Preset::default();
    loop {
        // Markers may be preceded by fill bytes 0xFF.
        while stream.get(at) == Some(&0xFF) && stream.get(at + 1) == Some(&0xFF) {
            at += 1;
        }
        let (Some(&0xFF), Some(&marker)) = (stream.get(at), stream.get(at + 1)) else {
            return Err(format!("no marker at byte {at} of the JPEG-LS stream"));
        };
        at += 2;
        if marker == EOI {
            return Err("the stream ends (EOI) without a scan".into());
        }
        let length = u16_at(stream, at)? as usize;
        let segment = stream
            .get(at + 2..at + length.max(2))
            .filter(|_| length >= 2)
            .ok_or_else(|| format!("the segment of marker 0xFF{marker:02X} runs past the end of the stream"))?;
        at += length;
        match marker {
            SOF55 => {
                if frame.is_some() {
                    return Err("the stream has two frame headers".into());
                }
                if segment.len() < 6 {
                    return Err("the SOF55 frame header is cut short".into());
                }
                let precision = segment[0];
                let (rows, columns) = (u16_at(segment, 1)? as u32, u16_at(segment, 3)? as u32);
                let components = segment[5];
                if !(2..=16).contains(&precision) {
                    return Err(format!("the sample precision is {precision} bits, outside 2..=16"));
                }
                if components != 1 {
                    return Err(format!("the image has {components} components, not the 1 of a scalar image"));
                }
                if rows == 0 {
                    return Err("the frame's height is 0 (given later by a DNL marker, which is not supported)".into());
                }
                if columns == 0 {
                    return Err("the frame's width is 0 (extended dimensions are not supported)".into());
                }
                if (columns, rows) != expected {
                    return Err(format!(
                        "the JPEG-LS image is {columns}x{rows} but Columns x Rows say {}x{}",
                        expected.0, expected.1
                    ));
                }
                frame = Some((precision, columns, rows));
            }
            LSE => match segment.first() {
                Some(1) if segment.len() >= 11 => {
                    let v = |i: usize| u16_at(segment, 1 + 2 * i);
                    preset = Preset { maxval: v(0)?, t1: v(1)?, t2: v(2)?, t3: v(3)?, reset: v(4)? };
                }
                Some(1) => return Err("the LSE preset parameters are cut short".into()),
                Some(2 | 3) => return Err("the stream uses a mapping table (palette), which is not supported".into()),
                Some(4) => return Err("the stream uses extended dimensions, which are not supported".into()),
                Some(id) => return Err(format!("an LSE marker of unknown type {id}")),
                None => return Err("an empty LSE marker segment".into()),
            },
            DRI => {
                if segment.len() >= 2 && u16_at(segment, 0)? != 0 {
                    return Err("the stream uses restart intervals (DRI), which are not supported".into());
                }
            }
            0xE0..=0xEF | COM => {}
            SOS => {
                let (precision, columns, rows) = frame.ok_or("the scan comes before the frame header")?;
                if segment.len() < 6 || segment[0] != 1 {
                    return Err(format!(
                        "the scan header is not one of a single component ({} bytes, {} components)",
                        segment.len(),
                        segment.first().copied().unwrap_or(0)
                    ));
                }
                if segment[2] != 0 {
                    return Err(format!("the scan uses mapping table {}, which is not supported", segment[2]));
                }
                let near = segment[3] as i32;
                if segment[5] & 0x0F != 0 {
                    return Err(format!(
                        "the scan uses a point transform of {} bits, not supported",
                        segment[5] & 0x0F
                    ));
                }
                let coding = Coding::new(precision, near, preset)?;
                let samples = decode_scan(&stream[at..], columns as usize, rows as usize, &coding)?;
                return Ok(JpegLsImage { width: columns, height: rows, precision, near: near as u16, samples });
            }
            DNL => return Err("the stream has a DNL marker, which is not supported".into()),
            other => return Err(format!("the stream has marker 0xFF{other:02X}, which JPEG-LS does not use here")),
        }
    }
}

/// Decodes the scan's lines (T.87 annex A, one component).
fn decode_scan(scan: &[u8], width: usize, height: usize, coding: &Coding) -> Result<Vec<u16>> {
    let count = width.checked_mul(height).ok_or("the image's size overflows")?;
    let mut samples: Vec<u16> = Vec::new();
    samples.try_reserve_exact(count).map_err(|_| format!("cannot allocate {count} samples"))?;
    let initial_a = ((coding.range as i64 + 32) / 64).max(2);
    let mut contexts = [Context { a: initial_a, b: 0, c: 0, n: 1 }; CONTEXTS];
    let mut runs =
        [RunContext { a: initial_a, n: 1, nn: 0, kind: 0 }, RunContext { a: initial_a, n: 1, nn: 0, kind: 1 }];
    let mut run_index = 0usize;
    let mut bits = Bits::new(scan);
    // Lines with one sample of padding on each side: index i + 1 holds column i. The line above
    // the first is zero; the padding left of a line is the first sample of the line above it,
    // right of the line above its last sample (T.87 A.2.1).
    let mut previous = vec![0i32; width + 2];
    let mut current = vec![0i32; width + 2];
    for _ in 0..height {
        previous[width + 1] = previous[width];
        current[0] = previous[1];
        let mut x = 0;
        while x < width {
            let ra = current[x];
            let rc = previous[x];
            let rb = previous[x + 1];
            let rd = previous[x + 2];
            let q = 81 * coding.quantize(rd - rb) + 9 * coding.quantize(rb - rc) + coding.quantize(rc - ra);
            if q != 0 {
                let sign = if q < 0 { -1 } else { 1 };
                let context = &mut contexts[(q * sign) as usize];
                let median = if rc >= ra.max(rb) {
                    ra.min(rb)
                } else if rc <= ra.min(rb) {
                    ra.max(rb)
                } else {
                    ra + rb - rc
                };
                let predicted = (median + sign * context.c as i32).clamp(0, coding.maxval);
                let k = context.golomb_k();
                let mapped = bits.golomb(k, coding.limit, coding.qbpp)?;
                let mut error = (mapped >> 1) ^ -(mapped & 1);
                if k == 0 && coding.near == 0 && 2 * context.b + context.n - 1 < 0 {
                    error = -error - 1;
                }
                context.update(error, coding.near, coding.reset);
                current[x + 1] = coding.reconstruct(predicted, sign * error);
                x += 1;
                continue;
            }
            // Run mode (T.87 A.7): a run of Ra, then, unless it reaches the end of the line, an
            // interruption sample.
            let remaining = width - x;
            let mut run = 0usize;
            while bits.bit()? == 1 {
                let length = 1usize << J[run_index];
                let taken = length.min(remaining - run);
                run += taken;
                if taken == length {
                    run_index = (run_index + 1).min(31);
                }
                if run == remaining {
                    break;
                }
            }
            if run != remaining {
                run += bits.bits(J[run_index] as u32)? as usize;
                if run > remaining {
                    return Err(format!("a run of {run} samples at column {x} passes the end of its line"));
                }
            }
            for v in &mut current[x + 1..x + 1 + run] {
                *v = ra;
            }
            x += run;
            if x == width {
                break;
            }
            let rb = previous[x + 1];
            let kind = ((ra - rb).abs() <= coding.near) as usize;
            let context = &mut runs[kind];
            let k = context.golomb_k();
            let mapped = bits.golomb(k, coding.limit - J[run_index] as u32 - 1, coding.qbpp)?;
            let error = context.error(mapped, k);
            context.update(error, mapped, coding.reset);
            current[x + 1] = if kind == 1 {
                coding.reconstruct(ra, error)
            } else {
                coding.reconstruct(rb, if rb > ra { error } else { -error })
            };
            run_index = run_index.saturating_sub(1);
            x += 1;
        }
        samples.extend(current[1..=width].iter().map(|&v| v as u16));
        std::mem::swap(&mut previous, &mut current);
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// T.87's default thresholds (C.2.4.1.1.1): 3, 7, 21 for 8 bits, 18, 67, 276 for 16 (the
    /// values MR_small's encoder wrote explicitly), NEAR raising them.
    #[test]
    fn default_thresholds() {
        let t = |p: u8, near: i32| {
            let c = Coding::new(p, near, Preset::default()).unwrap();
            (c.t1, c.t2, c.t3, c.reset)
        };
        assert_eq!(t(8, 0), (3, 7, 21, 64));
        assert_eq!(t(16, 0), (18, 67, 276, 64));
        assert_eq!(t(12, 0), (18, 67, 276, 64));
        assert_eq!(t(8, 2), (9, 17, 35, 64));
        // Below 128: FACTOR = 256 / (MAXVAL + 1), each at least 2, 3, 4.
        assert_eq!(t(4, 0), (2, 3, 4, 64));
        assert_eq!(t(6, 1), (3, 6, 12, 64));
    }

    /// Thresholds a preset leaves at 0 take their defaults, as CharLS reads them; a given one
    /// must lie between the one before it and MAXVAL.
    #[test]
    fn partly_given_thresholds() {
        let c = Coding::new(8, 0, Preset { t1: 10, ..Preset::default() }).unwrap();
        assert_eq!((c.t1, c.t2, c.t3), (10, 7, 21));
        let e = Coding::new(8, 0, Preset { t1: 10, t2: 9, ..Preset::default() }).unwrap_err();
        assert!(e.contains("T2 = 9 is outside 10..=255"), "{e}");
        let c = Coding::new(8, 0, Preset { maxval: 100, ..Preset::default() }).unwrap();
        assert_eq!((c.maxval, c.range, c.qbpp, c.limit), (100, 101, 7, 30));
    }
}
