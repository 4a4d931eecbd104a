//! Standard base64 for the histograms sent from the task processes to the launcher
//! ([`super::encode_histogram`]), by the `base64` crate.

use super::MetricsError;

/// Standard base64 (RFC 4648 alphabet, `+` and `/`): written with padding, read with or
/// without it, and lenient about the unused bits of the last symbol (as the hand-written
/// decoder this replaced was).
const B64: base64::engine::GeneralPurpose = base64::engine::GeneralPurpose::new(
    &base64::alphabet::STANDARD,
    base64::engine::GeneralPurposeConfig::new()
        .with_encode_padding(true)
        .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent)
        .with_decode_allow_trailing_bits(true),
);

/// Standard base64 with padding (the `base64` crate).
pub fn base64_encode(data: &[u8]) -> String {
    use base64::Engine;
    B64.encode(data)
}

/// Decodes standard base64 (padding optional, whitespace ignored). The error names the
/// offending byte's offset in the text without its whitespace.
pub fn base64_decode(text: &str) -> Result<Vec<u8>, MetricsError> {
    use base64::{DecodeError, Engine};
    let ws = |c: u8| matches!(c, b' ' | b'\n' | b'\r' | b'\t');
    let stripped: std::borrow::Cow<'_, [u8]> = if text.bytes().any(ws) {
        text.bytes().filter(|c| !ws(*c)).collect::<Vec<u8>>().into()
    } else {
        text.as_bytes().into()
    };
    B64.decode(&stripped).map_err(|e| {
        MetricsError::Base64(match e {
            DecodeError::InvalidByte(i, _) | DecodeError::InvalidLastSymbol(i, _) => i,
            DecodeError::InvalidLength(n) => n,
            DecodeError::InvalidPadding => stripped.len(),
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_roundtrip() {
        for len in 0..40usize {
            let data: Vec<u8> = (0..len).map(|i| (i * 37 + 11) as u8).collect();
            let enc = base64_encode(&data);
            assert_eq!(enc.len() % 4, 0);
            assert_eq!(base64_decode(&enc).unwrap(), data);
        }
        assert_eq!(base64_encode(b"Man"), "TWFu");
        assert_eq!(base64_encode(b"Ma"), "TWE=");
        assert!(base64_decode("TW*u").is_err());
        // What the hand-written decoder read, the crate reads too: no padding, whitespace.
        assert_eq!(base64_decode("TWE").unwrap(), b"Ma");
        assert_eq!(base64_decode("TW\nFu ").unwrap(), b"Man");
    }

    /// The hand-written encoder the `base64` crate replaced, kept as the reference: the
    /// crate's output is the same text, so histograms encoded by older runs (report.json,
    /// task results) and by this build are interchangeable.
    fn hand_written_base64(data: &[u8]) -> String {
        const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut out = String::new();
        for chunk in data.chunks(3) {
            let b = [
                chunk[0],
                chunk.get(1).copied().unwrap_or(0),
                chunk.get(2).copied().unwrap_or(0),
            ];
            let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
            for i in 0..4 {
                if i <= chunk.len() {
                    out.push(ABC[((n >> (18 - 6 * i)) & 63) as usize] as char);
                } else {
                    out.push('=');
                }
            }
        }
        out
    }

    #[test]
    fn the_crate_encodes_histograms_as_the_hand_written_encoder_did() {
        for len in 0..300usize {
            let data: Vec<u8> = (0..len).map(|i| (i * 131 + len * 7) as u8).collect();
            assert_eq!(
                base64_encode(&data),
                hand_written_base64(&data),
                "length {len}"
            );
        }
        let mut h = crate::metrics::new_histogram();
        for v in [1u64, 17, 950, 12_345, 1_000_000, 59_000_000_000] {
            h.record(v).unwrap();
        }
        let bytes = crate::metrics::histogram_to_bytes(&h).unwrap();
        let text = crate::metrics::encode_histogram(&h).unwrap();
        assert_eq!(text, hand_written_base64(&bytes));
        assert_eq!(crate::metrics::decode_histogram(&text).unwrap(), h);
    }
}
