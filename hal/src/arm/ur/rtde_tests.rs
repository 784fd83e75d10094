use proptest::prelude::*;

use super::*;

fn roundtrip(p: &Package, sender: Sender) -> Package {
    let bytes = p.encode().expect("encodes");
    let (q, used) = Package::parse(&bytes, sender)
        .expect("parses")
        .expect("whole");
    assert_eq!(used, bytes.len());
    q
}

#[test]
fn every_package_round_trips_from_its_sender() {
    let client = [
        Package::RequestProtocolVersion { version: 2 },
        Package::GetControllerVersion,
        Package::SetupOutputs {
            frequency_hz: 500.0,
            names: vec!["timestamp".into(), "actual_q".into()],
        },
        Package::SetupInputs {
            names: vec!["input_int_register_24".into()],
        },
        Package::Start,
        Package::Pause,
        Package::Data {
            recipe_id: 1,
            payload: vec![0, 0, 0, 7],
        },
    ];
    for p in &client {
        assert_eq!(&roundtrip(p, Sender::Client), p);
    }
    let controller = [
        Package::ProtocolVersionAccepted { accepted: true },
        Package::ControllerVersion {
            major: 5,
            minor: 11,
            bugfix: 6,
            build: 1234,
        },
        Package::SetupReply {
            direction: Direction::Output,
            recipe_id: 1,
            answers: vec![SetupAnswer::Type(FieldType::Double), SetupAnswer::NotFound],
        },
        Package::SetupReply {
            direction: Direction::Input,
            recipe_id: 0,
            answers: vec![SetupAnswer::InUse],
        },
        Package::Accepted {
            kind: kind::START,
            accepted: true,
        },
        Package::Text {
            message: "hello".into(),
            source: "ur-sim".into(),
            level: MessageLevel::Warning,
        },
    ];
    for p in &controller {
        assert_eq!(&roundtrip(p, Sender::Controller), p);
    }
}

#[test]
fn a_trailing_comma_in_a_setup_adds_no_field() {
    let mut bytes = vec![0, 0, b'I'];
    bytes.extend_from_slice(b"input_int_register_0,input_int_register_1,");
    let n = bytes.len() as u16;
    bytes[..2].copy_from_slice(&n.to_be_bytes());
    let (p, _) = Package::parse(&bytes, Sender::Client)
        .expect("ok")
        .expect("whole");
    assert_eq!(
        p,
        Package::SetupInputs {
            names: vec!["input_int_register_0".into(), "input_int_register_1".into()]
        }
    );
}

#[test]
fn the_wire_is_big_endian_with_the_size_first() {
    let bytes = Package::RequestProtocolVersion { version: 2 }
        .encode()
        .expect("encodes");
    assert_eq!(bytes, vec![0, 5, b'V', 0, 2]);
    let v = Package::ControllerVersion {
        major: 5,
        minor: 1,
        bugfix: 0,
        build: 0x0102_0304,
    }
    .encode()
    .expect("encodes");
    assert_eq!(&v[..7], &[0, 19, b'v', 0, 0, 0, 5]);
    assert_eq!(&v[15..], &[1, 2, 3, 4]);
}

#[test]
fn the_field_table_has_the_types_the_stock_client_decodes() {
    let out = |n| field_type(n, Direction::Output);
    assert_eq!(out("timestamp"), Some(FieldType::Double));
    for n in [
        "actual_q",
        "actual_qd",
        "target_q",
        "ft_raw_wrench",
        "payload_inertia",
    ] {
        assert_eq!(out(n), Some(FieldType::Vector6d), "{n}");
    }
    for n in [
        "robot_mode",
        "safety_mode",
        "output_int_register_0",
        "output_int_register_47",
    ] {
        assert_eq!(out(n), Some(FieldType::Int32), "{n}");
    }
    for n in ["runtime_state", "robot_status_bits", "safety_status_bits"] {
        assert_eq!(out(n), Some(FieldType::Uint32), "{n}");
    }
    assert_eq!(out("joint_mode"), Some(FieldType::Vector6Int32));
    assert_eq!(out("actual_digital_input_bits"), Some(FieldType::Uint64));
    assert_eq!(out("output_double_register_19"), Some(FieldType::Double));
    assert_eq!(out("payload_cog"), Some(FieldType::Vector3d));
    assert_eq!(out("input_int_register_3"), Some(FieldType::Int32));
    assert_eq!(out("output_int_register_48"), None);
    assert_eq!(out("output_int_register_01"), None);
    assert_eq!(out("actual_Q"), None);
    let inp = |n| field_type(n, Direction::Input);
    assert_eq!(inp("input_double_register_30"), Some(FieldType::Double));
    assert_eq!(inp("input_int_register_0"), Some(FieldType::Int32));
    assert_eq!(inp("input_bit_register_64"), Some(FieldType::Bool));
    assert_eq!(inp("input_bit_register_63"), None);
    assert_eq!(inp("output_int_register_0"), None);
    assert_eq!(inp("actual_q"), None);
}

#[test]
fn a_recipe_decodes_what_it_encodes_and_refuses_another_recipe() {
    let recipe = Recipe {
        id: 3,
        types: vec![
            FieldType::Double,
            FieldType::Vector6d,
            FieldType::Int32,
            FieldType::Uint32,
        ],
    };
    let values = [
        Value::Double(1.5),
        Value::Vector6d([0.1, -0.2, 0.3, 0.4, 0.5, -0.6]),
        Value::Int32(-7),
        Value::Uint32(1 << 31),
    ];
    let Package::Data { recipe_id, payload } = recipe.encode(&values).expect("encodes") else {
        panic!("not data");
    };
    assert_eq!(payload.len(), recipe.payload_bytes());
    assert_eq!(recipe.decode(recipe_id, &payload).expect("decodes"), values);
    assert_eq!(
        recipe.decode(4, &payload),
        Err(RtdeError::WrongRecipe {
            expected: 3,
            got: 4
        })
    );
    assert!(matches!(
        recipe.decode(3, &payload[..payload.len() - 1]),
        Err(RtdeError::Truncated { .. })
    ));
    let mut long = payload.clone();
    long.push(0);
    assert!(matches!(
        recipe.decode(3, &long),
        Err(RtdeError::TrailingBytes { .. })
    ));
    assert!(recipe.encode(&values[..2]).is_err());
    assert!(
        recipe
            .encode(&[values[1], values[0], values[2], values[3]])
            .is_err()
    );
}

#[test]
fn bad_headers_and_payloads_are_errors() {
    assert_eq!(
        Package::parse(&[0, 2, b'V'], Sender::Client),
        Err(RtdeError::BadSize { size: 2 })
    );
    assert_eq!(Package::parse(&[0, 4, b'V'], Sender::Client), Ok(None));
    assert!(matches!(
        Package::parse(&[0, 4, b'V', 1], Sender::Client),
        Err(RtdeError::Truncated { .. })
    ));
    assert_eq!(
        Package::parse(&[0, 3, b'x'], Sender::Client),
        Err(RtdeError::UnknownType { kind: b'x' })
    );
    assert!(matches!(
        Package::parse(&[0, 5, b'S', 1, 1], Sender::Controller),
        Err(RtdeError::TrailingBytes { .. })
    ));
    let long = vec!["actual_q"; 300];
    let setup = Package::SetupInputs {
        names: long.iter().map(|s| s.to_string()).collect(),
    };
    assert!(matches!(
        setup.encode(),
        Err(RtdeError::SetupTooLong { .. })
    ));
}

#[tokio::test]
async fn a_stream_read_stops_at_a_truncated_package() {
    let mut bytes = Package::Start.encode().expect("encodes");
    bytes.extend_from_slice(&[0, 9, b'U', 1]);
    let mut reader = &bytes[..];
    assert_eq!(
        read_package(&mut reader, Sender::Client)
            .await
            .expect("start"),
        Package::Start
    );
    let e = read_package(&mut reader, Sender::Client).await;
    assert!(
        matches!(e, Err(ReadError::Bad(RtdeError::Truncated { .. }))),
        "{e:?}"
    );
    let e = read_package(&mut reader, Sender::Client).await;
    assert!(matches!(e, Err(ReadError::Closed)), "{e:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn parsing_any_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300),
                                      controller in any::<bool>()) {
        let sender = if controller { Sender::Controller } else { Sender::Client };
        let mut rest = &bytes[..];
        while let Ok(Some((_, used))) = Package::parse(rest, sender) {
            prop_assert!(used >= HEADER_BYTES && used <= rest.len());
            rest = &rest[used..];
        }
    }

    #[test]
    fn a_corrupted_valid_package_never_panics(kind in proptest::sample::select(b"VvOISPUM".to_vec()),
                                              payload in proptest::collection::vec(any::<u8>(), 0..80),
                                              flip in any::<(usize, u8)>(),
                                              controller in any::<bool>()) {
        let sender = if controller { Sender::Controller } else { Sender::Client };
        let mut bytes = vec![0, 0, kind];
        bytes.extend_from_slice(&payload);
        let n = bytes.len() as u16;
        bytes[..2].copy_from_slice(&n.to_be_bytes());
        let i = flip.0 % bytes.len();
        bytes[i] ^= flip.1;
        let _ = Package::parse(&bytes, sender);
        let recipe = Recipe { id: 1, types: vec![FieldType::Vector6d, FieldType::Uint32, FieldType::Bool] };
        let _ = recipe.decode(bytes[2], &bytes[HEADER_BYTES.min(bytes.len())..]);
    }

    #[test]
    fn data_values_round_trip(q in proptest::array::uniform6(-10.0f64..10.0), i in any::<i32>(),
                              u in any::<u64>(), b in any::<bool>()) {
        let recipe = Recipe { id: 9, types: vec![FieldType::Vector6d, FieldType::Int32, FieldType::Uint64, FieldType::Bool] };
        let values = [Value::Vector6d(q), Value::Int32(i), Value::Uint64(u), Value::Bool(b)];
        let p = recipe.encode(&values).expect("encodes");
        let bytes = p.encode().expect("wire");
        let (back, _) = Package::parse(&bytes, Sender::Controller).expect("ok").expect("whole");
        let Package::Data { recipe_id, payload } = back else { panic!("not data") };
        prop_assert_eq!(recipe.decode(recipe_id, &payload).expect("decodes"), values.to_vec());
    }
}
