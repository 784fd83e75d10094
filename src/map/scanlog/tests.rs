use super::*;

#[test]
fn parses_nodes_and_points() {
    let log = "# comment\nNODE 1 2 3 0 0 0\n0.5 0 0\n 9 9 9 indented: skipped\n\n0 0.5 0\nNODE 0 0 0 0 0 1.5707964\n1 0 0";
    let scans = read_scan_log(log).unwrap();
    assert_eq!(scans.len(), 2);
    assert_eq!(scans[0].points_in_sensor.len(), 2);
    assert_eq!(scans[0].points_in_world()[0], Point3::new(1.5, 2.0, 3.0));
    let p = scans[1].points_in_world()[0];
    assert!((p.x).abs() < 1e-6 && (p.y - 1.0).abs() < 1e-6);
    assert_eq!(
        scans[1].points_in_sensor.len(),
        1,
        "last line without newline counts"
    );
}

#[test]
fn fast_float_parse_matches_the_general_parser() {
    let cases = [
        "0",
        "-0",
        "+0",
        "1",
        "-1",
        "0.5",
        "1.78549",
        "-0.92753",
        "16777216",
        "16777217",
        "0.0000000001",
        "123.4567",
        ".5",
        "5.",
        "-.5",
        "1e3",
        "nan",
        "inf",
        "-",
        "+",
        ".",
        "1..2",
        "0.1234567890",
        "9.999999",
        "3.14159265358979",
        "000123.000",
        "0.00000000001",
        "12345678.9",
    ];
    for c in cases {
        assert_eq!(
            parse_f32(c).map(f32::to_bits),
            c.parse::<f32>().ok().map(f32::to_bits),
            "{c}"
        );
        let (text, fast) = Cursor { text: c, pos: 0 }.number().unwrap();
        assert_eq!(text, c);
        if let Some(v) = fast {
            assert_eq!(
                Some(v.to_bits()),
                c.parse::<f32>().ok().map(f32::to_bits),
                "{c}"
            );
        }
    }
    // Exhaustive over short decimals.
    let mut x: u32 = 0;
    for _ in 0..200_000 {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let int = x % 100_000;
        let frac = (x >> 8) % 100_000;
        for s in [
            format!("{int}.{frac:05}"),
            format!("-{}.{frac}", int % 100),
            format!("{frac}"),
        ] {
            let want = s.parse::<f32>().ok().map(f32::to_bits);
            assert_eq!(parse_f32(&s).map(f32::to_bits), want, "{s}");
            let (_, fast) = Cursor { text: &s, pos: 0 }.number().unwrap();
            assert_eq!(fast.map(f32::to_bits).or(want), want, "{s}");
        }
    }
}

/// A source that hands out a few bytes per read, so that chunk
/// boundaries fall everywhere.
struct Trickle<'a> {
    bytes: &'a [u8],
    step: usize,
}

impl std::io::Read for Trickle<'_> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        self.step = self.step % 7 + 1;
        let n = self.step.min(out.len()).min(self.bytes.len());
        out[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        Ok(n)
    }
}

fn streamed(text: &str) -> Result<Vec<LogScan>, String> {
    let mut r = ScanLogReader::new(Trickle {
        bytes: text.as_bytes(),
        step: 0,
    });
    let mut scans = Vec::new();
    loop {
        match r.next_scan() {
            Ok(Some(s)) => scans.push(s),
            Ok(None) => return Ok(scans),
            Err(e) => return Err(e.to_string()),
        }
    }
}

#[test]
fn streaming_gives_the_same_scans_and_errors_as_the_whole_text() {
    let logs = [
        "# comment\nNODE 1 2 3 0 0 0\n0.5 0 0\n 9 9 9 indented: skipped\n\n0 0.5 0\nNODE 0 0 0 0 0 1.5707964\n1 0 0",
        "NODE 0 0 0 0 0 0\r\n1 2 3\r\n\r\nNODE 1 1 1 0 0 0\r\n",
        "NODE 0 0 0 0 0 0\nNODE 1 0 0 0 0 0\nNODE 2 0 0 0 0 0\n4 5 6\n",
        "NODE 0 0 0 0 0 0\n1 2\n",
        "NODE 0 0 0 0 0 0\n1  2.5 é\n",
        "# c\nNODE 0 0 0\n",
        "1 2 3\n",
        "# only\n",
        "",
        "NODE 0 0 nan 0 0 0\n",
        "NODE 0 0 0 0 0 0\nnan 1 inf\n3 4 5 extra fields\n",
    ];
    for log in logs {
        // Debug text, so that NaN points compare equal.
        let whole = format!("{:?}", read_scan_log(log).map_err(|e| e.to_string()));
        assert_eq!(format!("{:?}", streamed(log)), whole, "{log:?}");
    }
    // A generated log of many scans, compared point for point.
    let mut log = String::new();
    for s in 0..5 {
        log.push_str(&format!("NODE {s}.5 -0.25 1 0.1 -0.2 {s}\n"));
        for i in 0..(300 * s + 1) {
            log.push_str(&format!("{}.{:03} -{} {}e-1\n", i % 7, i % 1000, i % 3, i));
        }
    }
    let whole = read_scan_log(&log).unwrap();
    assert_eq!(streamed(&log).unwrap(), whole);
    assert_eq!(whole.len(), 5);
}

#[test]
fn streaming_refuses_text_that_is_not_utf8_and_overlong_lines() {
    let bytes = b"NODE 0 0 0 0 0 0\n1 2 3\n1 \xff 3\n";
    let mut r = ScanLogReader::new(&bytes[..]);
    assert_eq!(
        r.next_scan().unwrap_err().to_string(),
        "line 3: not UTF-8 text"
    );
    let long = format!("NODE 0 0 0 0 0 0\n1 2 3{}", " ".repeat(MAX_LINE_BYTES + 10));
    let mut r = ScanLogReader::new(long.as_bytes());
    assert_eq!(
        r.next_scan().unwrap_err().to_string(),
        format!("line 2: longer than {MAX_LINE_BYTES} bytes")
    );
}

#[test]
fn errors_name_the_line() {
    let e = read_scan_log("NODE 0 0 0 0 0 0\n1 2\n").unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 2, column 4: expected 3 numbers, found 2"
    );
    let e = read_scan_log("NODE 0 0 0 0 0 0\n1 x 2\n").unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 2, column 3: field 2: \"x\" is not a number"
    );
    let e = read_scan_log("NODE 0 0 0 0 0 0\n1  2.5 é\n").unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 2, column 8: field 3: \"é\" is not a number"
    );
    let e = read_scan_log("# c\nNODE 0 0 0\n").unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 2, column 11: expected 6 numbers, found 3"
    );
    let e = read_scan_log("1 2 3\n").unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 1, column 1: a point before the first NODE line"
    );
    assert!(matches!(
        read_scan_log("# only\n"),
        Err(ScanLogError::NoScans)
    ));
    assert!(read_scan_log("NODE 0 0 nan 0 0 0\n").is_err());
    let ok = read_scan_log("NODE 0 0 0 0 0 0\nnan 1 inf\n").unwrap();
    assert!(ok[0].points_in_sensor[0].x.is_nan());
}
