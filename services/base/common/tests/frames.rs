//! Frame pub/sub round trip in one process (own iceoryx2 namespace): header fields, size, bytes
//! borrowed from shared memory; malformed and oversized frames rejected and counted by reason.

use iceoryx2::prelude::*;
use rt_common::frames::{open_frames, FramePub, FrameSub};
use shared_types::frame::{encoding, FrameHeader};
use shared_types::LAYOUT_VERSION;

fn run_id(tag: &str) -> String {
    format!("test-frames-{}-{tag}", std::process::id())
}

fn checksum(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf29ce484222325u64, |h, &x| (h ^ x as u64).wrapping_mul(0x100000001b3))
}

#[test]
fn frame_round_trip_keeps_header_size_and_pixels() {
    let run = run_id("rt");
    let node = rt_common::ipc::node(&run, "t").unwrap();
    let name = rt_common::topics::CAMERA.name(&run, 1);
    let (w, h) = (64u32, 48u32);
    let mut sub = FrameSub::new(&node, &name, 4, (w * h * 3) as usize).unwrap();
    let mut publ = FramePub::new(&node, &name, (w * h * 3) as usize, 7).unwrap();
    let mut hdr = FrameHeader::raw(1, w, h, encoding::RGB8);
    hdr.header.sim_time_ns = 40_000_000;
    hdr.header.source_seq = 8;
    let pattern = |i: usize| (i * 31 % 251) as u8;
    publ.send_with(hdr, |px| px.iter_mut().enumerate().for_each(|(i, p)| *p = pattern(i))).unwrap();
    let want: Vec<u8> = (0..(w * h * 3) as usize).map(pattern).collect();
    let got = sub
        .recv_with(|hd, px| {
            // Borrowed from the sample: the slice lives in the shared-memory segment.
            (*hd, px.len(), checksum(px), px.as_ptr() as usize)
        })
        .unwrap()
        .expect("a frame");
    let (hd, len, sum, _ptr) = got;
    assert_eq!(
        (hd.camera_id, hd.width_px, hd.height_px, hd.encoding, hd.stride_bytes, hd.data_bytes),
        (1, w, h, encoding::RGB8, w * 3, w * h * 3)
    );
    assert_eq!(
        (hd.header.sim_time_ns, hd.header.source_seq, hd.header.epoch, hd.header.seq, hd.header.layout_version),
        (40_000_000, 8, 7, 0, LAYOUT_VERSION)
    );
    assert!(hd.header.wall_time_ns > 0);
    assert_eq!(len, want.len());
    assert_eq!(sum, checksum(&want));
    assert_ne!(sum, checksum(&vec![0u8; want.len()]));
    assert_eq!(sub.stats().accepted, 1);
    assert_eq!(sub.stats().rejected_total(), 0);
    assert!(sub.recv().unwrap().is_none());
    drop((sub, publ, node));
    rt_common::ipc::remove_namespace_if_unused(&run);
}

#[test]
fn malformed_and_oversized_frames_are_rejected_and_counted() {
    let run = run_id("bad");
    let node = rt_common::ipc::node(&run, "t").unwrap();
    let name = rt_common::topics::CAMERA.name(&run, 0);
    let (w, h) = (32u32, 24u32);
    let limit = (w * h * 3) as usize;
    let mut sub = FrameSub::new(&node, &name, 16, limit).unwrap();
    // A raw publisher that writes whatever header it is given (a buggy or hostile peer).
    let svc = open_frames(&node, &name).unwrap();
    let raw = svc.publisher_builder().initial_max_slice_len(4 * limit).allocation_strategy(AllocationStrategy::Static).create().unwrap();
    let send = |hdr: FrameHeader, n: usize| {
        let mut s = raw.loan_slice_uninit(n).unwrap();
        *s.user_header_mut() = hdr;
        s.write_from_fn(|i| i as u8).send().unwrap();
    };
    let good = FrameHeader::raw(0, w, h, encoding::RGB8);
    let mut bad_layout = good;
    bad_layout.header.layout_version = LAYOUT_VERSION + 1;
    let mut bad_enc = good;
    bad_enc.encoding = 99;
    let mut bad_size = good;
    bad_size.width_px = 0;
    let mut bad_stride = good;
    bad_stride.stride_bytes = w * 3 - 1;
    let mut mismatch = good;
    mismatch.data_bytes -= 3;
    let big = FrameHeader::raw(0, 2 * w, 2 * h, encoding::RGB8); // 4 × the limit
    let truncated = good; // declares the full frame, carries half
    send(bad_layout, limit);
    send(bad_enc, limit);
    send(bad_size, limit);
    send(bad_stride, limit);
    send(mismatch, limit);
    send(big, 4 * limit);
    send(truncated, limit / 2);
    send(good, limit);
    let mut seen = 0;
    while let Some(hd) = sub.recv_with(|hd, px| (*hd, px.len())).unwrap() {
        assert_eq!(hd.1, limit);
        seen += 1;
    }
    let st = sub.stats();
    eprintln!("accepted {}, rejected {:?}; last error: {:?}", st.accepted, st.rejected, sub.last_error().map(|e| e.to_string()));
    assert_eq!(seen, 1, "only the well-formed frame comes through");
    assert_eq!(st.accepted, 1);
    // layout, encoding, size, stride, size mismatch, oversized, truncated: one each.
    assert_eq!(st.rejected, [1, 1, 1, 1, 1, 1, 1]);
    assert_eq!(st.rejected_total(), 7);
    drop((sub, raw, svc, node));
    rt_common::ipc::remove_namespace_if_unused(&run);
}
