use super::records::parse_attachment;
use super::*;
use mcap::records::op;

#[test]
fn not_mcap_is_an_error_naming_the_file() {
    let err = Reader::from_stream(&b"hello, world"[..], "run.mcap", ReadOptions::default())
        .err()
        .unwrap();
    assert_eq!(
        err.to_string(),
        "run.mcap: not an MCAP file (bad magic at offset 0)"
    );
}

#[test]
fn empty_and_magic_prefix_are_truncated_recordings() {
    for n in 0..8 {
        let rec = read_all_from_bytes(&MAGIC[..n], "x.mcap", ReadOptions::default()).unwrap();
        assert!(rec.messages.is_empty());
        assert!(
            matches!(
                rec.status,
                ReadStatus::Damaged(Damage {
                    kind: DamageKind::Truncated,
                    ..
                })
            ),
            "{n}"
        );
    }
}

/// The body of the first attachment record of an MCAP file (top-level records after the
/// magic: opcode u8, length u64 LE, body).
fn first_attachment_body(file: &[u8]) -> Vec<u8> {
    let mut at = MAGIC.len();
    while at + 9 <= file.len() {
        let len = u64::from_le_bytes(file[at + 1..at + 9].try_into().unwrap()) as usize;
        if file[at] == op::ATTACHMENT {
            return file[at + 9..at + 9 + len].to_vec();
        }
        at += 9 + len;
    }
    panic!("no attachment record in the file");
}

/// `parse_attachment`, failing the test with `case` if it panics.
fn parse_no_panic(body: &[u8], case: &str) -> std::result::Result<AttachmentRecord, String> {
    std::panic::catch_unwind(|| parse_attachment(body, true))
        .unwrap_or_else(|_| panic!("parse_attachment panicked on {case}"))
}

#[test]
fn attachment_parser_rejects_short_records() {
    use crate::msgs::{topics, Header, RigSample};
    use crate::writer::{EvdpMetadata, Recorder, RecorderOptions};
    const NAME: &str = "truth.toml";
    const MEDIA: &str = "application/toml";
    const DATA: &[u8] = b"[sensors]\nrate_hz = 1000.0\n";
    // a real attachment record, written by the crate's writer after one message (so its
    // log and create times are not 0)
    let t = 1_767_225_600_000_000_000u64;
    let mut rec = Recorder::new(
        std::io::Cursor::new(Vec::new()),
        "mem.mcap",
        &EvdpMetadata::default(),
        RecorderOptions::default(),
    )
    .unwrap();
    let sample = RigSample {
        header: Header::new(t, "rig"),
        ..Default::default()
    };
    rec.write(topics::RIG_SAMPLE, t, t, &sample).unwrap();
    rec.attach(NAME, MEDIA, DATA).unwrap();
    let file = rec.finish_into_inner().unwrap().1.into_inner();
    let body = first_attachment_body(&file);

    // layout: log time u64, create time u64, name, media type (u32 length + bytes each),
    // data length u64, data, CRC u32 of everything before it
    let media_at = 16 + 4 + NAME.len();
    let len_at = media_at + 4 + MEDIA.len();
    let data_at = len_at + 8;
    let crc_at = data_at + DATA.len();
    assert_eq!(body.len(), crc_at + 4, "writer's record layout");
    let crc = u32::from_le_bytes(body[crc_at..].try_into().unwrap());
    assert_eq!(crc, crc32fast::hash(&body[..crc_at]), "writer's CRC");
    assert_ne!(crc, 0, "the CRC check is exercised");

    // untouched: parses, with and without the data
    let expected = AttachmentRecord {
        name: NAME.into(),
        media_type: MEDIA.into(),
        log_time: t,
        create_time: t,
        size: DATA.len() as u64,
        data: DATA.to_vec(),
    };
    assert_eq!(
        parse_no_panic(&body, "the writer's record"),
        Ok(expected.clone())
    );
    assert_eq!(
        parse_attachment(&body, false),
        Ok(AttachmentRecord {
            data: Vec::new(),
            ..expected
        })
    );

    // truncated at every length: the first incomplete field is named
    let fields = [
        (8, "no log time"),
        (16, "no create time"),
        (media_at, "bad name"),
        (len_at, "bad media type"),
        (data_at, "no data length"),
        (crc_at, "data longer than the record"),
        (body.len(), "no CRC"),
    ];
    for n in 0..body.len() {
        let what = fields.iter().find(|(end, _)| n < *end).unwrap().1;
        let case = format!("the record truncated to {n} of {} bytes", body.len());
        let e = parse_no_panic(&body[..n], &case).expect_err(&case);
        assert_eq!(e, format!("bad attachment record: {what}"), "{case}");
    }

    let with = |at: usize, bytes: &[u8]| {
        let mut b = body.clone();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        b
    };
    let rejected = |b: &[u8], case: &str, error: &str| {
        let e = parse_no_panic(b, case).expect_err(case);
        assert!(e.contains(error), "{case}: `{e}`, expected `{error}`");
    };
    let mismatch = format!("attachment {NAME}: CRC mismatch");

    // media type length past the end of the record, huge, or shorter (the data length is
    // then read from the media type's last byte); media type not UTF-8
    let past_end = (body.len() - media_at - 4 + 1) as u32;
    for l in [past_end, u32::MAX] {
        let case = format!("media type length {l}");
        rejected(&with(media_at, &l.to_le_bytes()), &case, "bad media type");
    }
    let shorter = (MEDIA.len() as u32 - 1).to_le_bytes();
    rejected(
        &with(media_at, &shorter),
        "media type length - 1",
        "data longer than the record",
    );
    rejected(
        &with(media_at + 4, &[0xFF]),
        "media type not UTF-8",
        "bad media type",
    );

    // data length: into the CRC, past the end, overflowing, or shorter (the CRC is then
    // read from the data's last byte)
    let n = DATA.len() as u64;
    for (l, error) in [
        (n + 1, "no CRC"),
        (n + 4, "no CRC"),
        (n + 5, "data longer than the record"),
        (u64::MAX, "data longer than the record"),
        (n - 1, mismatch.as_str()),
    ] {
        rejected(
            &with(len_at, &l.to_le_bytes()),
            &format!("data length {l}"),
            error,
        );
    }

    // CRC: a wrong CRC, or a changed byte under it (times, name, media type, data)
    let wrong = crc ^ 1;
    let e = parse_no_panic(&with(crc_at, &wrong.to_le_bytes()), "wrong CRC").unwrap_err();
    assert_eq!(
        e,
        format!("{mismatch} (saved {wrong:08X}, calculated {crc:08X})")
    );
    for at in [0, 8, 20, media_at + 4, data_at, crc_at - 1] {
        let b = with(at, &[body[at] ^ 0x20]);
        rejected(&b, &format!("byte {at} changed"), ": CRC mismatch");
    }
    // a zero CRC means "not computed" (MCAP) and is not checked
    let no_crc = with(crc_at, &[0; 4]);
    let mut b = no_crc.clone();
    b[data_at] ^= 0x20;
    assert_eq!(parse_no_panic(&no_crc, "CRC 0").unwrap().data, DATA);
    assert!(parse_no_panic(&b, "CRC 0, data changed").is_ok());

    // any single changed byte is rejected (structure or CRC), never a panic
    for (at, &orig) in body.iter().enumerate() {
        for v in [0x00, 0xFF, orig ^ 0x80] {
            if v != orig {
                let case = format!("byte {at} = {v:#04X}");
                parse_no_panic(&with(at, &[v]), &case).expect_err(&case);
            }
        }
    }
}
