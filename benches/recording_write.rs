//! What the recording's file options cost: a run folder's `run.mcap`
//! read back and its messages written again with the `mcap` crate (the
//! writer Foxglove's SDK wraps) under each option set (chunk size,
//! compression, CRCs), thread CPU and file size, three rounds; and the
//! run's `replay.mlr` LZ4 frame compressed again with and without its
//! block and content checksums.
//!
//! Run: `cargo bench --bench recording_write -- RUN_DIR` (a folder from
//! `mavlaunch run`). `-- --test` (as `cargo test --benches` passes it):
//! a small recording made here goes through the same path and must read
//! back whole.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::io::{Cursor, Read};
use std::path::Path;
use std::time::Duration;

use mavlaunch::cpu_time::thread_cpu;

/// One message as read: its channel, log time and bytes.
type Message = (std::sync::Arc<mcap::Channel<'static>>, u64, Vec<u8>);

struct Options {
    name: &'static str,
    compression: Option<mcap::Compression>,
    chunk_bytes: u64,
    crcs: bool,
}

const OPTIONS: [Options; 6] = [
    Options {
        name: "lz4, 1 MiB chunks (the SDK's default, before)",
        compression: Some(mcap::Compression::Lz4),
        chunk_bytes: 1 << 20,
        crcs: true,
    },
    Options {
        name: "lz4, 4 MiB chunks",
        compression: Some(mcap::Compression::Lz4),
        chunk_bytes: 4 << 20,
        crcs: true,
    },
    Options {
        name: "lz4, 256 KiB chunks",
        compression: Some(mcap::Compression::Lz4),
        chunk_bytes: 256 << 10,
        crcs: true,
    },
    Options {
        name: "none, 1 MiB chunks (now)",
        compression: None,
        chunk_bytes: 1 << 20,
        crcs: true,
    },
    Options {
        name: "none, 8 MiB chunks",
        compression: None,
        chunk_bytes: 8 << 20,
        crcs: true,
    },
    Options {
        name: "none, 1 MiB chunks, no CRCs",
        compression: None,
        chunk_bytes: 1 << 20,
        crcs: false,
    },
];

fn read_messages(bytes: &[u8]) -> Vec<Message> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.clone(), m.log_time, m.data.into_owned())
        })
        .collect()
}

/// The writer's options for `o`.
fn write_options(o: &Options) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(o.compression)
        .chunk_size(Some(o.chunk_bytes))
        .calculate_chunk_crcs(o.crcs)
        .calculate_data_section_crc(o.crcs)
}

/// Writes `messages` through `w`, each channel and schema added once.
fn write_messages<W: std::io::Write + std::io::Seek>(
    w: &mut mcap::Writer<W>,
    messages: &[Message],
) {
    let mut ids = std::collections::HashMap::new();
    for (channel, t, data) in messages {
        let id = *ids.entry(channel.id).or_insert_with(|| {
            let schema = channel
                .schema
                .as_ref()
                .map_or(0, |s| w.add_schema(&s.name, &s.encoding, &s.data).unwrap());
            w.add_channel(
                schema,
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
            )
            .unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 0,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&header, data).unwrap();
    }
    w.finish().unwrap();
}

/// Writes `messages` with `o`; the file's bytes and the thread CPU spent.
fn write(messages: &[Message], o: &Options) -> (Vec<u8>, Duration) {
    let start = thread_cpu().unwrap();
    let mut w = write_options(o)
        .create(Cursor::new(Vec::with_capacity(16 << 20)))
        .unwrap();
    write_messages(&mut w, messages);
    drop(w);
    let spent = thread_cpu().unwrap() - start;
    // Written again to keep the bytes: the timing above holds no copy.
    let mut out = Cursor::new(Vec::new());
    {
        let mut w = write_options(o).create(&mut out).unwrap();
        write_messages(&mut w, messages);
    }
    (out.into_inner(), spent)
}

fn mcap_options(messages: &[Message]) {
    let bytes: usize = messages.iter().map(|m| m.2.len()).sum();
    println!("{} messages, {bytes} bytes of payload", messages.len());
    for round in 1..=3 {
        for o in &OPTIONS {
            let (file, spent) = write(messages, o);
            println!(
                "round {round}  {:48} {:7.2} ms  {:>10} bytes",
                o.name,
                spent.as_secs_f64() * 1e3,
                file.len()
            );
            // The rewrite reads back whole.
            assert_eq!(read_messages(&file).len(), messages.len(), "{}", o.name);
        }
    }
}

fn replay_frame(path: &Path) {
    let record = std::fs::read(path).unwrap();
    // The magic (8 bytes) and the version (4), then one LZ4 frame.
    let mut plain = Vec::new();
    lz4_flex::frame::FrameDecoder::new(&record[12..])
        .read_to_end(&mut plain)
        .unwrap();
    println!(
        "replay.mlr: {} bytes, {} in its frame uncompressed",
        record.len(),
        plain.len()
    );
    for (blocks, content) in [(true, true), (false, true), (false, false)] {
        let start = thread_cpu().unwrap();
        let mut info = lz4_flex::frame::FrameInfo::new();
        info.block_checksums = blocks;
        info.content_checksum = content;
        info.block_size = lz4_flex::frame::BlockSize::Max256KB;
        let mut enc =
            lz4_flex::frame::FrameEncoder::with_frame_info(info, Vec::with_capacity(8 << 20));
        std::io::Write::write_all(&mut enc, &plain).unwrap();
        let out = enc.finish().unwrap();
        let spent = thread_cpu().unwrap() - start;
        println!(
            "block checksums {blocks:5}, content checksum {content:5}: {:6.2} ms, {} bytes",
            spent.as_secs_f64() * 1e3,
            out.len()
        );
    }
}

/// A small recording made with the SDK, as the short mode's input.
fn small_recording() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mcap");
    let ctx = foxglove::Context::new();
    let mcap = ctx
        .mcap_writer()
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let channel = ctx
        .channel_builder("/events")
        .build::<foxglove::messages::Log>();
    for i in 0..100u64 {
        let log = foxglove::messages::Log {
            message: format!("event {i}"),
            ..foxglove::messages::Log::default()
        };
        channel.log_with_time(&log, i * 1_000_000);
    }
    mcap.close().unwrap();
    std::fs::read(&path).unwrap()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--test") {
        let messages = read_messages(&small_recording());
        assert_eq!(messages.len(), 100);
        for o in &OPTIONS {
            let (file, _) = write(&messages, o);
            assert_eq!(read_messages(&file), messages, "{}", o.name);
        }
        println!("recording_write: the short mode's 100 messages read back under every option");
        return;
    }
    let Some(dir) = args.iter().find(|a| !a.starts_with("--")) else {
        eprintln!("usage: cargo bench --bench recording_write -- RUN_DIR");
        std::process::exit(2);
    };
    let dir = Path::new(dir);
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    mcap_options(&read_messages(&bytes));
    replay_frame(&dir.join("replay.mlr"));
}
