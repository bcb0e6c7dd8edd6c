//! The DJI app's image codec, as the board reads it: a lossy WebP of the grey preview
//! (dji-app-link.md §2.3), decoded by libwebp, the reference decoder (the same library the
//! simulator encodes with). The DJI link and the simulator's `paper` pipeline decode through this
//! one function, so the simulator's frames are the frames a flight sees.
//!
//! The design decision a reader would question: only the luma plane is decoded into the frame
//! and the chroma is ignored. The app sends grey (R = G = B), so its chroma is neutral and the
//! grey is the luma, widened from video range (16-235) to 0-255 as an RGB decoder would; this
//! skips the chroma upsampling and the colour conversion, and the frame buffer is written in
//! place.

use image::GrayImage;

use super::MAX_IMAGE_SIDE_PX;

/// Why a payload is not a frame.
#[derive(Debug, thiserror::Error)]
pub enum WebpError {
    /// The header is not a WebP image's (or is truncated).
    #[error("{len} bytes are not a WebP image (no readable WebP header)")]
    NotWebp {
        /// The payload's length.
        len: usize,
    },
    /// The header claims a side above [`MAX_IMAGE_SIDE_PX`]: refused before any allocation.
    #[error(
        "a {width}x{height} WebP image is larger than the {MAX_IMAGE_SIDE_PX} px cap on a side"
    )]
    TooLarge {
        /// Width the header gives, pixels.
        width: u32,
        /// Height the header gives, pixels.
        height: u32,
    },
    /// The header is read but the image data does not decode.
    #[error("a {width}x{height} WebP image of {len} bytes does not decode (corrupt or truncated)")]
    Corrupt {
        /// Width the header gives, pixels.
        width: u32,
        /// Height the header gives, pixels.
        height: u32,
        /// The payload's length.
        len: usize,
    },
}

/// Decodes a WebP payload to grey (the app sends R = G = B, so the luma is the grey).
///
/// # Errors
/// When the bytes are not a WebP image that decodes, or claim a side above
/// [`MAX_IMAGE_SIDE_PX`] ([`WebpError`]).
pub fn decode_grey(bytes: &[u8]) -> Result<GrayImage, WebpError> {
    let mut out = GrayImage::new(0, 0);
    GreyDecoder::default().decode_into(bytes, &mut out)?;
    Ok(out)
}

/// A decoder that keeps its chroma scratch between frames, for a stream of frames.
#[derive(Debug, Default)]
pub struct GreyDecoder {
    /// The U and V planes libwebp writes beside the luma; not read.
    chroma: Vec<u8>,
}

impl GreyDecoder {
    /// Decodes `bytes` into `out`, which is reallocated only when its size is not the image's.
    ///
    /// # Errors
    /// As [`decode_grey`]; `out` is then unspecified.
    pub fn decode_into(&mut self, bytes: &[u8], out: &mut GrayImage) -> Result<(), WebpError> {
        let (mut w, mut h) = (0, 0);
        // SAFETY: libwebp reads at most `bytes.len()` bytes and writes the two ints.
        let ok = unsafe { libwebp_sys::WebPGetInfo(bytes.as_ptr(), bytes.len(), &mut w, &mut h) };
        if ok == 0 || w <= 0 || h <= 0 {
            return Err(WebpError::NotWebp { len: bytes.len() });
        }
        let (width, height) = (w as u32, h as u32);
        if width > MAX_IMAGE_SIDE_PX || height > MAX_IMAGE_SIDE_PX {
            return Err(WebpError::TooLarge { width, height });
        }
        if out.dimensions() != (width, height) {
            *out = GrayImage::new(width, height);
        }
        let (cw, ch) = (width.div_ceil(2) as usize, height.div_ceil(2) as usize);
        self.chroma.resize(2 * cw * ch, 0);
        let (u, v) = self.chroma.split_at_mut(cw * ch);
        let luma: &mut [u8] = out;
        // SAFETY: each plane's pointer is valid for the size passed with it, with the stride
        // of a tightly packed plane of the header's size; libwebp checks that every plane is
        // large enough and writes nothing otherwise.
        let written = unsafe {
            libwebp_sys::WebPDecodeYUVInto(
                bytes.as_ptr(),
                bytes.len(),
                luma.as_mut_ptr(),
                luma.len(),
                w,
                u.as_mut_ptr(),
                u.len(),
                cw as i32,
                v.as_mut_ptr(),
                v.len(),
                cw as i32,
            )
        };
        if written.is_null() {
            return Err(WebpError::Corrupt {
                width,
                height,
                len: bytes.len(),
            });
        }
        let table = full_range_table();
        for p in luma.iter_mut() {
            *p = table[*p as usize];
        }
        Ok(())
    }
}

/// Video-range luma (16 = black, 235 = white, ITU-R BT.601) to full-range grey, rounded and
/// clamped: what an RGB decoder gives for neutral chroma.
fn full_range_table() -> [u8; 256] {
    std::array::from_fn(|y| {
        ((y as f32 - 16.0) * (255.0 / 219.0))
            .round()
            .clamp(0.0, 255.0) as u8
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::ImageFormat;

    /// A grey frame with edges, ramps and flat areas, as the app's RGB bitmap, at quality 10.
    fn payload(w: u32, h: u32) -> Vec<u8> {
        let grey = |x: u32, y: u32| -> u8 {
            if (x / 40 + y / 40).is_multiple_of(2) {
                30 + (x % 40) as u8
            } else {
                200 + (y % 40) as u8
            }
        };
        let rgb: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).flat_map(move |x| [grey(x, y); 3]))
            .collect();
        let mut config = webp::WebPConfig::new().expect("libwebp's defaults");
        config.quality = 10.0;
        config.method = 3;
        webp::Encoder::from_rgb(&rgb, w, h)
            .encode_advanced(&config)
            .expect("libwebp encodes")
            .to_vec()
    }

    /// libwebp's luma against the `image` crate's RGB decoding and luma, the board's decoder
    /// before: the same frame within a level, but for rounding at a few pixels.
    #[test]
    fn the_grey_matches_an_rgb_decoders_within_a_level() {
        let bytes = payload(321, 243);
        let ours = decode_grey(&bytes).expect("decodes");
        let theirs = image::load_from_memory_with_format(&bytes, ImageFormat::WebP)
            .expect("the image crate decodes")
            .into_luma8();
        assert_eq!(ours.dimensions(), theirs.dimensions());
        let diffs: Vec<i32> = ours
            .as_raw()
            .iter()
            .zip(theirs.as_raw())
            .map(|(&a, &b)| (a as i32 - b as i32).abs())
            .collect();
        let beyond_one = diffs.iter().filter(|&&d| d > 1).count();
        let max = diffs.iter().copied().max().unwrap_or(0);
        // Chroma ringing at the checker's corners reaches the RGB decoder's luma (R, G and B
        // weigh it differently) and not ours: allow 0.5 % of pixels off by more, never by more
        // than a few levels.
        assert!(
            beyond_one * 200 <= diffs.len(),
            "{beyond_one} pixels differ by > 1"
        );
        assert!(max <= 4, "largest difference {max}");
    }

    #[test]
    fn the_output_buffer_is_reused_at_the_same_size() {
        let bytes = payload(64, 48);
        let mut decoder = GreyDecoder::default();
        let mut out = GrayImage::new(64, 48);
        let buffer = out.as_raw().as_ptr();
        decoder.decode_into(&bytes, &mut out).expect("decodes");
        assert_eq!(out.as_raw().as_ptr(), buffer);
        // A different size is reallocated, not misread.
        let mut small = GrayImage::new(3, 3);
        decoder.decode_into(&bytes, &mut small).expect("decodes");
        assert_eq!(small.dimensions(), (64, 48));
    }

    #[test]
    fn malformed_payloads_are_errors_never_panics() {
        let good = payload(64, 48);
        assert!(matches!(
            decode_grey(b"not a webp"),
            Err(WebpError::NotWebp { len: 10 })
        ));
        assert!(matches!(decode_grey(&[]), Err(WebpError::NotWebp { .. })));
        // The header survives, the data does not.
        let truncated = &good[..good.len() / 2];
        let e = decode_grey(truncated).expect_err("truncated");
        assert!(e.to_string().contains("64x48"), "{e}");
        let mut flipped = good.clone();
        for b in flipped.iter_mut().skip(40).step_by(7) {
            *b ^= 0x5a;
        }
        // Corrupt data may still decode to something; it must not panic.
        let _ = decode_grey(&flipped);
    }

    /// A lossless WebP header (RIFF, VP8L chunk, signature, 14-bit sides) of `w` x `h` pixels
    /// followed by `body`.
    fn vp8l(w: u32, h: u32, body: &[u8]) -> Vec<u8> {
        let bits = (w - 1) | ((h - 1) << 14);
        let mut chunk = vec![0x2f];
        chunk.extend_from_slice(&bits.to_le_bytes());
        chunk.extend_from_slice(body);
        let mut out = b"RIFF".to_vec();
        out.extend_from_slice(&(4 + 8 + chunk.len() as u32).to_le_bytes());
        out.extend_from_slice(b"WEBPVP8L");
        out.extend_from_slice(&(chunk.len() as u32).to_le_bytes());
        out.extend_from_slice(&chunk);
        out
    }

    #[test]
    fn a_frame_claiming_more_than_the_cap_is_refused() {
        let e = decode_grey(&vp8l(16384, 16384, &[0; 16])).expect_err("above the cap");
        assert!(
            matches!(
                e,
                WebpError::TooLarge {
                    width: 16384,
                    height: 16384
                }
            ),
            "refused by the size cap, not while decoding pixels: {e}"
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// The fuzz target `webp_frames`, as a short test: any payload decodes or is refused.
        #[test]
        fn arbitrary_payloads_decode_or_are_refused(
            w in 1u32..=64, h in 1u32..=64,
            body in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..256),
        ) {
            let _ = decode_grey(&body);
            let _ = decode_grey(&vp8l(w, h, &body));
        }
    }
}
