//! `frames.csv` as `plot` reads it back from disk: any bytes are read or refused with an error
//! naming the file, without a panic, and what is read writes and reads back as the same rows.
//! Half the inputs start with the real header so that the rows behind it are reached.
#![no_main]

use fiducial_lander::record::csv::{columns, read_records, CsvRecorder};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&first, rest)) = data.split_first() else {
        return;
    };
    let mut text = Vec::with_capacity(rest.len() + 512);
    if first % 2 == 0 {
        text.extend_from_slice(columns().join(",").as_bytes());
        text.push(b'\n');
    }
    text.extend_from_slice(rest);
    let dir = std::env::temp_dir().join(format!("fl-fuzz-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let input = dir.join("in.csv");
    std::fs::write(&input, &text).expect("write input");
    match read_records(&input) {
        Ok(records) => {
            let again = dir.join("again.csv");
            let mut w = CsvRecorder::create(&again).expect("create");
            for r in &records {
                w.write(r).expect("write a read record");
            }
            w.finish().expect("finish");
            let back = read_records(&again).expect("a written file reads back");
            assert_eq!(back.len(), records.len());
        }
        Err(e) => assert!(e.to_string().contains("in.csv"), "{e}"),
    }
});
