use super::*;
use proptest::prelude::*;

const PLAIN: &str = "pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;templ:60;temph:62;tof:10;h:0;\
                     bat:87;baro:123.45;time:0;agx:0.00;agy:0.00;agz:-1000.00;\r\n";
const WITH_PAD: &str = "mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:1;roll:-2;yaw:90;vgx:3;vgy:-4;\
                        vgz:5;templ:60;temph:62;tof:85;h:80;bat:50;baro:12.5;time:7;agx:1.5;\
                        agy:-2.25;agz:-998.00;\r\n";

#[test]
fn parses_the_plain_format() {
    let s = TelloState::parse(PLAIN).unwrap();
    assert_eq!(s.pad, None);
    assert_eq!(s.tof_cm, 10);
    assert_eq!(s.bat_pct, 87);
    assert_eq!(s.baro_m, 123.45);
    assert_eq!(s.agz_mg, -1000.0);
    assert_eq!(s.templ_c, 60);
    assert_eq!(s.temph_c, 62);
}

#[test]
fn parses_the_mission_pad_prefix() {
    let s = TelloState::parse(WITH_PAD).unwrap();
    assert_eq!(
        s.pad,
        Some(MissionPad {
            mid: -1,
            x_cm: 0,
            y_cm: 0,
            z_cm: 0,
            mpry_deg: [0, 0, 0]
        })
    );
    assert_eq!((s.pitch_deg, s.roll_deg, s.yaw_deg), (1, -2, 90));
    assert_eq!((s.vgx_dm_s, s.vgy_dm_s, s.vgz_dm_s), (3, -4, 5));
    assert_eq!((s.h_cm, s.time_s), (80, 7));
}

#[test]
fn converts_to_si_in_the_mav_frame() {
    let s = TelloState::parse(WITH_PAD).unwrap();
    let t = s.to_telemetry(Instant::now(), true);
    assert!((t.height_m - 0.80).abs() < 1e-12);
    assert!((t.tof_m - 0.85).abs() < 1e-12);
    assert!((t.velocity_m_s.x - 0.3).abs() < 1e-12);
    assert!((t.velocity_m_s.y - 0.4).abs() < 1e-12);
    assert!((t.velocity_m_s.z + 0.5).abs() < 1e-12);
    assert!((t.yaw_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((t.roll_rad + 2f64.to_radians()).abs() < 1e-12);
    assert_eq!(t.motor_time_s, 7.0);
    assert_eq!(t.battery_pct, 50);
    assert!(t.motors_running);
}

#[test]
fn ignores_unknown_fields_and_missing_newline() {
    let text = format!("foo:bar;{}", PLAIN.trim_end()).replace("h:0;", "h:0;wifi:90;");
    let s = TelloState::parse(&text).unwrap();
    assert_eq!(s.bat_pct, 87);
}

#[test]
fn rejects_garbage() {
    assert!(matches!(
        TelloState::parse("hello world"),
        Err(StateParseError::Malformed(_))
    ));
    assert!(matches!(
        TelloState::parse(""),
        Err(StateParseError::Missing("pitch"))
    ));
    assert!(matches!(
        TelloState::parse(&PLAIN.replace("bat:87", "bat:x")),
        Err(StateParseError::InvalidValue { field: "bat", .. })
    ));
    assert!(matches!(
        TelloState::parse(&PLAIN.replace("bat:87", "bat:187")),
        Err(StateParseError::InvalidValue { field: "bat", .. })
    ));
    assert!(matches!(
        TelloState::parse(&PLAIN.replace("baro:123.45", "baro:NaN")),
        Err(StateParseError::InvalidValue { field: "baro", .. })
    ));
    assert!(matches!(
        TelloState::parse(&PLAIN.replace("tof:10;", "")),
        Err(StateParseError::Missing("tof"))
    ));
    assert!(matches!(
        TelloState::parse(&PLAIN.replace("h:0", ":0")),
        Err(StateParseError::Malformed(_))
    ));
    assert!(matches!(
        TelloState::parse_bytes(&[0xff, 0xfe, b';']),
        Err(StateParseError::NotUtf8)
    ));
    assert!(matches!(
        TelloState::parse_bytes(&[b'a'; 2000]),
        Err(StateParseError::TooLong(2000))
    ));
    assert!(TelloState::parse(&WITH_PAD.replace("mpry:0,0,0", "mpry:0,0")).is_err());
}

fn arb_state() -> impl Strategy<Value = TelloState> {
    let pad = proptest::option::of(
        (
            -2..10i32,
            -500..500i32,
            -500..500i32,
            -500..500i32,
            proptest::array::uniform3(-180..180i32),
        )
            .prop_map(|(mid, x_cm, y_cm, z_cm, mpry_deg)| MissionPad {
                mid,
                x_cm,
                y_cm,
                z_cm,
                mpry_deg,
            }),
    );
    let attitude = proptest::array::uniform3(-180..180i32);
    let velocity = proptest::array::uniform3(-100..100i32);
    let ints = proptest::array::uniform5(-1000..10_000i32);
    let hundredths = proptest::array::uniform4(-200_000..200_000i64);
    (pad, attitude, velocity, ints, 0..=100u8, hundredths).prop_map(|(pad, a, v, i, bat, c)| {
        TelloState {
            pad,
            pitch_deg: a[0],
            roll_deg: a[1],
            yaw_deg: a[2],
            vgx_dm_s: v[0],
            vgy_dm_s: v[1],
            vgz_dm_s: v[2],
            templ_c: i[0],
            temph_c: i[1],
            tof_cm: i[2],
            h_cm: i[3],
            bat_pct: bat,
            baro_m: c[0] as f64 / 100.0,
            time_s: i[4],
            agx_mg: c[1] as f64 / 100.0,
            agy_mg: c[2] as f64 / 100.0,
            agz_mg: c[3] as f64 / 100.0,
        }
    })
}

proptest! {
    #[test]
    fn arbitrary_strings_never_panic(text in ".{0,300}") {
        let _ = TelloState::parse(&text);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = TelloState::parse_bytes(&bytes);
    }

    #[test]
    fn valid_strings_round_trip(state in arb_state()) {
        let text = state.to_string();
        let parsed = TelloState::parse(&text).unwrap();
        prop_assert_eq!(parsed, state);
    }

    #[test]
    fn mutated_valid_strings_never_panic(
        state in arb_state(),
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), 0..3u8), 1..8),
    ) {
        let mut bytes = state.to_string().into_bytes();
        for (at, byte, op) in edits {
            let at = at % (bytes.len() + 1);
            match op {
                0 => bytes.insert(at, byte),
                1 if at < bytes.len() => { bytes.remove(at); }
                _ if at < bytes.len() => bytes[at] = byte,
                _ => {}
            }
        }
        let _ = TelloState::parse_bytes(&bytes);
    }
}
