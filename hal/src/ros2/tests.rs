//! The ROS 2 layer's messages pinned by golden CDR bytes, and the
//! Fibonacci action over DDS on loopback (each test on its own ROS domain).

use std::time::Duration;

use byteorder::LittleEndian;
use serde::Serialize;

use super::fibonacci;
use super::msgs::*;

fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    cdr_encoding::to_vec::<T, LittleEndian>(value).expect("encodes")
}

#[test]
fn string_and_trigger_match_jazzys_cdr_layout() {
    let s = StringMsg { data: "hi".into() };
    assert_eq!(encode(&s), [3, 0, 0, 0, b'h', b'i', 0]);
    // The empty request's one uint8 member.
    assert_eq!(encode(&TriggerRequest::default()), [0]);
    let r = TriggerResponse {
        success: true,
        message: "ok".into(),
    };
    // bool, then the string's length 4-aligned.
    assert_eq!(encode(&r), [1, 0, 0, 0, 3, 0, 0, 0, b'o', b'k', 0]);
    let (back, _) =
        cdr_encoding::from_bytes::<TriggerResponse, LittleEndian>(&encode(&r)).expect("decodes");
    assert_eq!(back, r);
}

#[test]
fn joint_state_and_diagnostics_match_jazzys_cdr_layout() {
    let js = JointState {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: String::new(),
        },
        name: vec!["a".into()],
        position: vec![0.5],
        velocity: vec![],
        effort: vec![],
    };
    let mut golden = vec![1, 0, 0, 0, 2, 0, 0, 0]; // stamp
    golden.extend([1, 0, 0, 0, 0]); // frame_id "": length 1, a NUL
    golden.extend([0, 0, 0]); // pad to 4
    golden.extend([1, 0, 0, 0, 2, 0, 0, 0, b'a', 0]); // name: 1 string "a"
    golden.extend([0, 0]); // pad to 4
    golden.extend([1, 0, 0, 0]); // position: 1 double (offset 28)
    // The double at offset 32: 8-aligned already.
    golden.extend(0.5f64.to_le_bytes());
    golden.extend([0, 0, 0, 0, 0, 0, 0, 0]); // velocity, effort: empty
    assert_eq!(encode(&js), golden);

    let d = DiagnosticArray {
        header: Header::default(),
        status: vec![DiagnosticStatus {
            level: level::WARN,
            name: "n".into(),
            message: String::new(),
            hardware_id: String::new(),
            values: vec![],
        }],
    };
    let mut golden = vec![0; 8];
    golden.extend([1, 0, 0, 0, 0, 0, 0, 0]); // frame "", pad
    golden.extend([1, 0, 0, 0]); // one status
    golden.push(level::WARN); // level: a byte
    golden.extend([0, 0, 0]); // pad
    golden.extend([2, 0, 0, 0, b'n', 0, 0, 0]); // name, pad
    golden.extend([1, 0, 0, 0, 0, 0, 0, 0]); // message, pad
    golden.extend([1, 0, 0, 0, 0, 0, 0, 0]); // hardware_id, pad
    golden.extend([0, 0, 0, 0]); // values: empty
    assert_eq!(encode(&d), golden);
}

#[test]
fn a_point_cloud_holds_little_endian_xyz_floats() {
    let c = PointCloud2::xyz(Header::default(), &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    assert_eq!(
        (c.height, c.width, c.point_step, c.row_step),
        (1, 2, 12, 24)
    );
    assert_eq!(c.data.len(), 24);
    assert_eq!(&c.data[12..16], &4.0f32.to_le_bytes());
    let names: Vec<_> = c
        .fields
        .iter()
        .map(|f| (f.name.as_str(), f.offset))
        .collect();
    assert_eq!(names, [("x", 0), ("y", 4), ("z", 8)]);
    let bytes = encode(&c);
    let (back, used) =
        cdr_encoding::from_bytes::<PointCloud2, LittleEndian>(&bytes).expect("decodes");
    assert_eq!((back, used), (c, bytes.len()));
    // The data is a sequence<uint8>: its length, then the bytes as they are.
    let at = bytes
        .windows(4)
        .rposition(|w| w == 24u32.to_le_bytes())
        .expect("the data's length");
    assert_eq!(&bytes[at + 4..at + 8], &1.0f32.to_le_bytes());
}

#[test]
fn fibonacci_follows_the_example_servers_rule() {
    assert_eq!(fibonacci::sequence(5), [0, 1, 1, 2, 3, 5]);
    assert_eq!(fibonacci::sequence(1), [0, 1]);
    assert_eq!(
        *fibonacci::sequence(fibonacci::MAX_ORDER)
            .last()
            .expect("terms"),
        1_134_903_170
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn our_fibonacci_client_and_server_agree() {
    let server = tokio::spawn(fibonacci::serve(
        141,
        true,
        "/fibonacci",
        Duration::from_millis(20),
    ));
    let report = fibonacci::check_client(141, true, "/fibonacci", Duration::from_secs(15))
        .await
        .expect("every step passes");
    server.abort();
    assert_eq!(report.len(), 3, "{report:?}");
    assert!(report[0].contains("[0, 1, 1, 2, 3, 5]"), "{report:?}");
    assert!(report[1].contains("CANCELED"), "{report:?}");
    assert!(report[2].contains("rejected"), "{report:?}");
}
