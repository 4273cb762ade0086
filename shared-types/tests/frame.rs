//! Frame-header checks: good frames pass, malformed and oversized ones are rejected with the reason.
use proptest::prelude::*;
use shared_types::frame::{encoding, FrameError, FrameHeader, FrameStats};

const PAIR_LIMIT: usize = 2 * 640 * 480 * 3;

#[test]
fn a_640x480_rgb_frame_passes() {
    let h = FrameHeader::raw(0, 640, 480, encoding::RGB8);
    assert_eq!(h.data_bytes, 921_600);
    h.validate(921_600, PAIR_LIMIT).unwrap();
}

#[test]
fn malformed_frames_name_what_is_wrong() {
    let good = FrameHeader::raw(1, 640, 480, encoding::RGB8);
    let mut h = good;
    h.encoding = 77;
    assert_eq!(h.validate(921_600, PAIR_LIMIT), Err(FrameError::UnknownEncoding(77)));
    let mut h = good;
    h.width_px = 0;
    assert!(h.validate(921_600, PAIR_LIMIT).unwrap_err().to_string().contains("0×480"));
    let mut h = good;
    h.stride_bytes = 100;
    assert!(h.validate(921_600, PAIR_LIMIT).unwrap_err().to_string().contains("stride 100"));
    let mut h = good;
    h.data_bytes -= 1;
    assert!(h.validate(921_600, PAIR_LIMIT).unwrap_err().to_string().contains("needs 921600"));
    let h = good;
    assert_eq!(h.validate(1000, PAIR_LIMIT), Err(FrameError::Truncated { payload: 1000, declared: 921_600 }));
    let h = FrameHeader::raw(0, 4096, 4096, encoding::RGB8);
    let e = h.validate(usize::MAX, PAIR_LIMIT).unwrap_err().to_string();
    assert!(e.contains("exceeds the limit of 1843200"), "{e}");
    let mut h = good;
    h.header.layout_version = 99;
    assert!(h.validate(921_600, PAIR_LIMIT).unwrap_err().to_string().contains("layout version 99"));
}

#[test]
fn rejections_are_counted_by_reason() {
    let mut st = FrameStats::default();
    let good = FrameHeader::raw(0, 320, 240, encoding::MONO8);
    st.check(&good, 76_800, PAIR_LIMIT).unwrap();
    let mut bad = good;
    bad.encoding = 0;
    assert!(st.check(&bad, 76_800, PAIR_LIMIT).is_err());
    assert!(st.check(&good, 10, PAIR_LIMIT).is_err());
    assert_eq!(st.accepted, 1);
    assert_eq!(st.rejected_total(), 2);
    assert_eq!(st.rejected[1], 1);
    assert_eq!(st.rejected[6], 1);
}

proptest! {
    /// Any header with any payload length: no panic, and a frame is accepted only when every byte
    /// it declares is inside the payload and within the limit.
    #[test]
    fn validation_never_accepts_an_out_of_bounds_frame(
        w in 0u32..10_000, h in 0u32..10_000, enc in 0u32..6, stride in 0u32..40_000, data in 0u32..u32::MAX,
        payload in 0usize..4_000_000, version in prop_oneof![Just(shared_types::LAYOUT_VERSION), 0u32..10],
    ) {
        let mut f = FrameHeader::raw(0, 1, 1, encoding::RGB8);
        f.width_px = w;
        f.height_px = h;
        f.encoding = enc;
        f.stride_bytes = stride;
        f.data_bytes = data;
        f.header.layout_version = version;
        if f.validate(payload, PAIR_LIMIT).is_ok() {
            prop_assert!(data as usize <= payload && data as usize <= PAIR_LIMIT);
            prop_assert!(w > 0 && h > 0);
            if let Some(bpp) = encoding::bytes_per_pixel(enc) {
                prop_assert!(stride as u64 >= w as u64 * bpp as u64);
                prop_assert_eq!(stride as u64 * h as u64, data as u64);
            }
        }
    }

    /// Every consistent raw frame within the limit passes.
    #[test]
    fn consistent_frames_pass(w in 1u32..640, h in 1u32..480, enc in prop_oneof![Just(encoding::RGB8), Just(encoding::BGR8), Just(encoding::MONO8)]) {
        let f = FrameHeader::raw(0, w, h, enc);
        prop_assert!(f.validate(f.data_bytes as usize, PAIR_LIMIT).is_ok());
    }
}
