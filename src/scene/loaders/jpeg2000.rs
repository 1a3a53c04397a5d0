//! JPEG 2000 (ISO/IEC 15444-1) for one grey-scale image, through OpenJPEG 2.5 (the C reference
//! decoder DICOM toolkits use, fuzzed continuously by OSS-Fuzz; `openjpeg-sys` builds it from
//! source): DICOM's `.4.90` (lossless only) and `.4.91` pixel data.
//!
//! The stream is read from memory through callbacks that never read past its end. The frame
//! header (SIZ) is parsed here first (one component, the caller's size, a bounded tile count),
//! since OpenJPEG allocates per tile and component as it reads it; OpenJPEG's own reading of it
//! is then checked again (sampled on the full grid, at most 16 bits) before any sample is
//! decoded, so a forged header allocates little. A JP2 wrapper is unwrapped to its codestream
//! (its palette is not applied: DICOM forbids the wrapper, and a palette would change the
//! samples after the checks). The `reversible` flag reads the main header's wavelet only (a
//! tile's COD may differ, and a reversible stream with dropped layers is lossy). Decoding
//! is in strict mode (a truncated stream is an error, not a partial image); OpenJPEG's error
//! messages become the error's text and nothing is printed. Every handle is released on every
//! path by the guard that holds it.

use std::ffi::{c_char, c_void, CStr};

use openjpeg_sys as opj;

/// A decoded image: `samples` holds `width × height` values, row by row, as JPEG 2000 gives
/// them (two's complement when `signed`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Jpeg2000Image {
    /// Samples per line.
    pub width: u32,
    /// Lines.
    pub height: u32,
    /// Bits per sample.
    pub precision: u32,
    /// Whether the samples are signed.
    pub signed: bool,
    /// Whether the stream uses the reversible 5/3 wavelet, so it can be lossless.
    pub reversible: bool,
    /// The samples, line by line, each in `precision` bits (sign-extended when signed).
    pub samples: Vec<i32>,
}

type Result<T> = std::result::Result<T, String>;

/// The bytes OpenJPEG reads, and how far it has read.
struct Source<'a> {
    data: &'a [u8],
    at: usize,
}

unsafe extern "C" fn read(buffer: *mut c_void, count: usize, user: *mut c_void) -> usize {
    // SAFETY: `user` is the `Source` that outlives the stream (see `decode`), and OpenJPEG
    // passes a buffer of at least `count` bytes.
    let source = unsafe { &mut *(user as *mut Source) };
    let left = source.data.len() - source.at;
    if left == 0 {
        return usize::MAX; // OpenJPEG's end of stream: (OPJ_SIZE_T)-1
    }
    let n = count.min(left);
    // SAFETY: n bytes in bounds on both sides, and the regions do not overlap.
    unsafe { std::ptr::copy_nonoverlapping(source.data.as_ptr().add(source.at), buffer as *mut u8, n) };
    source.at += n;
    n
}

unsafe extern "C" fn skip(count: i64, user: *mut c_void) -> i64 {
    // SAFETY: as in `read`.
    let source = unsafe { &mut *(user as *mut Source) };
    if count < 0 {
        return -1;
    }
    let n = (count as u64).min((source.data.len() - source.at) as u64) as usize;
    source.at += n;
    n as i64
}

unsafe extern "C" fn seek(to: i64, user: *mut c_void) -> opj::OPJ_BOOL {
    // SAFETY: as in `read`.
    let source = unsafe { &mut *(user as *mut Source) };
    if to < 0 || to as u64 > source.data.len() as u64 {
        return 0;
    }
    source.at = to as usize;
    1
}

/// Collects OpenJPEG's error messages into the `String` behind `user`.
unsafe extern "C" fn collect_error(message: *const c_char, user: *mut c_void) {
    if message.is_null() || user.is_null() {
        return;
    }
    // SAFETY: `user` is the `String` that outlives the codec, `message` a C string.
    let (errors, text) = unsafe { (&mut *(user as *mut String), CStr::from_ptr(message)) };
    if errors.len() < 1000 {
        if !errors.is_empty() {
            errors.push_str("; ");
        }
        errors.push_str(text.to_string_lossy().trim());
    }
}

unsafe extern "C" fn ignore(_message: *const c_char, _user: *mut c_void) {}

/// Owns the codec, the stream and the image; releases them in reverse order of creation.
struct Handles {
    codec: *mut opj::opj_codec_t,
    stream: *mut opj::opj_stream_t,
    image: *mut opj::opj_image_t,
}

impl Drop for Handles {
    fn drop(&mut self) {
        // SAFETY: each pointer is null or a live handle created by OpenJPEG, released once.
        unsafe {
            if !self.image.is_null() {
                opj::opj_image_destroy(self.image);
            }
            if !self.stream.is_null() {
                opj::opj_stream_destroy(self.stream);
            }
            if !self.codec.is_null() {
                opj::opj_destroy_codec(self.codec);
            }
        }
    }
}

/// The codestream of a JP2 file: the payload of its first `jp2c` box. DICOM forbids the JP2
/// wrapper (PS3.5 A.4.4) but some writers add it; its palette and channel boxes, which would
/// change the components after the checks, are not applied.
fn jp2_codestream(file: &[u8]) -> Result<&[u8]> {
    let mut at = 0usize;
    while at + 8 <= file.len() {
        let length = u32::from_be_bytes([file[at], file[at + 1], file[at + 2], file[at + 3]]) as u64;
        let kind = &file[at + 4..at + 8];
        let (header, length) = match length {
            0 => (8, (file.len() - at) as u64),
            1 if at + 16 <= file.len() => {
                let mut long = [0u8; 8];
                long.copy_from_slice(&file[at + 8..at + 16]);
                (16, u64::from_be_bytes(long))
            }
            n => (8, n),
        };
        if length < header || length > (file.len() - at) as u64 {
            return Err(format!("the JP2 box at byte {at} claims {length} bytes, beyond the file"));
        }
        if kind == b"jp2c" {
            return Ok(&file[at + header as usize..at + length as usize]);
        }
        at += length as usize;
    }
    Err("the JP2 file has no codestream (jp2c) box".into())
}

/// The frame header (SIZ) read here, before OpenJPEG sees the stream: OpenJPEG allocates per
/// tile and component from it (about 6 KB a tile, 1 KB a component), so a tiny forged header
/// could ask for gigabytes before any check of ours.
fn check_siz(codestream: &[u8], expected: (u32, u32)) -> Result<()> {
    let u32_at = |at: usize| codestream.get(at..at + 4).map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
    let u16_at = |at: usize| codestream.get(at..at + 2).map(|b| u16::from_be_bytes([b[0], b[1]]));
    let cut = || "the JPEG 2000 frame header (SIZ) is cut short".to_string();
    let [x, y, x0, y0, tx, ty, tx0, ty0] = [8, 12, 16, 20, 24, 28, 32, 36].map(u32_at);
    let (Some(x), Some(y), Some(x0), Some(y0), Some(tx), Some(ty), Some(tx0), Some(ty0)) =
        (x, y, x0, y0, tx, ty, tx0, ty0)
    else {
        return Err(cut());
    };
    let components = u16_at(40).ok_or_else(cut)?;
    if components != 1 {
        return Err(format!("the JPEG 2000 image has {components} components, not the 1 of a scalar image"));
    }
    let (width, height) = (x.saturating_sub(x0), y.saturating_sub(y0));
    if (width, height) != expected {
        return Err(format!(
            "the JPEG 2000 image is {width}x{height} but Columns x Rows say {}x{}",
            expected.0, expected.1
        ));
    }
    if tx == 0 || ty == 0 {
        return Err("the JPEG 2000 tiles are 0 samples wide or high".into());
    }
    let tiles = (x.saturating_sub(tx0) as u64).div_ceil(tx as u64) * (y.saturating_sub(ty0) as u64).div_ceil(ty as u64);
    // Tiles of 16 x 16 samples on average at the least (real files use 64 x 64 and up, or one).
    let most = (width as u64 * height as u64 / 256).max(64);
    if tiles > most {
        return Err(format!(
            "the JPEG 2000 image of {width}x{height} has {tiles} tiles of {tx}x{ty}, more than the {most} allowed (tiles \
             of 256 samples on average)"
        ));
    }
    Ok(())
}

/// Decodes a JPEG 2000 codestream (or a JP2 file, which some writers put in DICOM) of one
/// component, refusing it before OpenJPEG reads it unless its image is `expected` (columns,
/// rows) in size, of one component, in a sane number of tiles.
pub fn decode(stream: &[u8], expected: (u32, u32)) -> Result<Jpeg2000Image> {
    let stream =
        if stream.starts_with(&[0, 0, 0, 0x0C, b'j', b'P', b' ', b' ']) { jp2_codestream(stream)? } else { stream };
    if !stream.starts_with(&[0xFF, 0x4F, 0xFF, 0x51]) {
        return Err("the stream starts with neither a JPEG 2000 codestream (SOC, SIZ) nor a JP2 signature".into());
    }
    check_siz(stream, expected)?;
    let format = opj::CODEC_FORMAT::OPJ_CODEC_J2K;
    let mut source = Source { data: stream, at: 0 };
    let mut errors = String::new();
    let failed = |what: &str, errors: &str| {
        if errors.is_empty() {
            format!("{what} failed")
        } else {
            format!("{what} failed: {errors}")
        }
    };
    // SAFETY: plain C calls on handles created here; `source` and `errors` outlive the
    // handles (`Handles` is dropped first, at the end of this block's scope).
    unsafe {
        let mut h = Handles {
            codec: opj::opj_create_decompress(format),
            stream: std::ptr::null_mut(),
            image: std::ptr::null_mut(),
        };
        if h.codec.is_null() {
            return Err("OpenJPEG could not create a decoder".into());
        }
        let user = &mut errors as *mut String as *mut c_void;
        opj::opj_set_error_handler(h.codec, Some(collect_error), user);
        opj::opj_set_warning_handler(h.codec, Some(ignore), std::ptr::null_mut());
        opj::opj_set_info_handler(h.codec, Some(ignore), std::ptr::null_mut());
        let mut parameters = std::mem::zeroed::<opj::opj_dparameters_t>();
        opj::opj_set_default_decoder_parameters(&mut parameters);
        if opj::opj_setup_decoder(h.codec, &mut parameters) == 0 {
            return Err(failed("setting up the JPEG 2000 decoder", &errors));
        }
        opj::opj_decoder_set_strict_mode(h.codec, 1);
        h.stream = opj::opj_stream_create(1 << 16, 1);
        if h.stream.is_null() {
            return Err("OpenJPEG could not create a stream".into());
        }
        opj::opj_stream_set_read_function(h.stream, Some(read));
        opj::opj_stream_set_skip_function(h.stream, Some(skip));
        opj::opj_stream_set_seek_function(h.stream, Some(seek));
        opj::opj_stream_set_user_data(h.stream, &mut source as *mut Source as *mut c_void, None);
        opj::opj_stream_set_user_data_length(h.stream, stream.len() as u64);
        if opj::opj_read_header(h.stream, h.codec, &mut h.image) == 0 || h.image.is_null() {
            return Err(failed("reading the JPEG 2000 header", &errors));
        }
        let image = &*h.image;
        let (width, height) = (image.x1.saturating_sub(image.x0), image.y1.saturating_sub(image.y0));
        if image.numcomps != 1 {
            return Err(format!("the JPEG 2000 image has {} components, not the 1 of a scalar image", image.numcomps));
        }
        if (width, height) != expected {
            return Err(format!(
                "the JPEG 2000 image is {width}x{height} but Columns x Rows say {}x{}",
                expected.0, expected.1
            ));
        }
        let component = &*image.comps;
        if (component.dx, component.dy) != (1, 1) {
            return Err(format!(
                "the JPEG 2000 component is subsampled ({} x {}), not on the image's grid",
                component.dx, component.dy
            ));
        }
        if !(1..=16).contains(&component.prec) {
            return Err(format!("the JPEG 2000 samples have {} bits, outside 1..=16", component.prec));
        }
        let (precision, signed) = (component.prec, component.sgnd != 0);
        // The wavelet of the default coding style: 1 is the reversible 5/3, 0 the 9/7.
        let mut info = opj::opj_get_cstr_info(h.codec);
        let reversible = !info.is_null()
            && !(*info).m_default_tile_info.tccp_info.is_null()
            && (*(*info).m_default_tile_info.tccp_info).qmfbid == 1;
        if !info.is_null() {
            opj::opj_destroy_cstr_info(&mut info);
        }
        if opj::opj_decode(h.codec, h.stream, h.image) == 0 {
            return Err(failed("decoding the JPEG 2000 stream", &errors));
        }
        if opj::opj_end_decompress(h.codec, h.stream) == 0 {
            return Err(failed("finishing the JPEG 2000 stream", &errors));
        }
        // What was checked still holds (a codestream has no palette to change it; checked anyway).
        let image = &*h.image;
        if image.numcomps != 1 || image.comps.is_null() || (*image.comps).prec != precision {
            return Err("the JPEG 2000 image changed its components while decoding".into());
        }
        let component = &*image.comps;
        let count = width as usize * height as usize;
        if (component.w, component.h) != (width, height) || component.data.is_null() {
            return Err(format!(
                "the JPEG 2000 stream decoded to {}x{} samples, not its header's {width}x{height}",
                component.w, component.h
            ));
        }
        let mut samples = Vec::new();
        samples.try_reserve_exact(count).map_err(|_| format!("cannot allocate {count} samples"))?;
        samples.extend_from_slice(std::slice::from_raw_parts(component.data, count));
        Ok(Jpeg2000Image { width, height, precision, signed, reversible, samples })
    }
}
