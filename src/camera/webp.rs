//! The DJI app's image codec, as the board reads it: a lossy WebP of the grey preview, decoded
//! with the `image` crate's pure-Rust decoder (dji-app-link.md §2.3). The DJI link and the
//! simulator's `paper` pipeline decode through this one function, so the simulator's frames are
//! the frames a flight sees.

use std::io::Cursor;

use image::{GrayImage, ImageFormat, ImageReader, Limits};

use super::MAX_IMAGE_SIDE_PX;

/// Decodes a WebP payload to grey (the app sends R = G = B, so luma is the grey).
///
/// # Errors
/// When the bytes are not a WebP image that decodes, or its header claims a side above
/// [`MAX_IMAGE_SIDE_PX`] (refused before the pixels are allocated).
pub fn decode_grey(bytes: &[u8]) -> Result<GrayImage, image::ImageError> {
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE_PX);
    limits.max_image_height = Some(MAX_IMAGE_SIDE_PX);
    let mut reader = ImageReader::with_format(Cursor::new(bytes), ImageFormat::WebP);
    reader.limits(limits);
    Ok(reader.decode()?.into_luma8())
}

#[cfg(test)]
mod tests {
    use super::*;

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
            matches!(e, image::ImageError::Limits(_)),
            "refused by the size limit, not while decoding pixels: {e}"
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
