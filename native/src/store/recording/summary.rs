//! A cheap look at a recording from the MCAP summary sections.

use mcap::records::{Record, op};
use mcap::sans_io::{
    LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader, SummaryReaderOptions,
};
use saner_shared::ros::std_msgs::Header;
use std::collections::{BTreeMap, HashSet};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use crate::store::recording::error::{RecordingError, io_error};
use crate::store::recording::reader::{
    Kind, RECORD_LIMIT, bag_files, check_channel, decode_message, open_mcap, stamp_of, strict_message_reader,
};
use crate::store::recording::topics::{COLOR_COMPRESSED, COLOR_IMAGE, KEYFRAME};

/// One topic of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    pub name: String,
    /// `pkg/msg/Type` as the MCAP schema names it.
    pub type_name: String,
    pub message_count: u64,
}

/// What a recording holds, without its images.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    pub dir: PathBuf,
    /// Sorted by name.
    pub topics: Vec<TopicSummary>,
    /// Colour images, one per frame.
    pub frame_count: u64,
    /// The earliest and latest MCAP log time of any message, in nanoseconds.
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    /// The stamps of the keyframe marks, sorted.
    pub keyframe_marks: Vec<u64>,
}

#[derive(Debug, Default)]
struct Tally {
    topics: BTreeMap<String, (String, u64)>,
    first: Option<u64>,
    last: Option<u64>,
    marks: Vec<u64>,
}

impl Tally {
    fn add_topic(&mut self, topic: &str, type_name: &str, count: u64) {
        let entry = self
            .topics
            .entry(topic.to_owned())
            .or_insert_with(|| (type_name.to_owned(), 0));
        entry.1 = entry.1.saturating_add(count);
    }

    fn add_times(&mut self, first: u64, last: u64) {
        self.first = Some(self.first.map_or(first, |t| t.min(first)));
        self.last = Some(self.last.map_or(last, |t| t.max(last)));
    }
}

/// Topics, message counts, first and last log times and keyframe marks of the recording
/// `dir`, from each MCAP file's summary section (its CRC checked) and the chunks that hold
/// keyframe marks; images are never decoded. A file without a summary is read linearly,
/// still decoding only the marks. It does not check the data it does not read: a damaged
/// image chunk shows up in [`read_recording`](crate::store::recording::read_recording), not here.
pub fn summarize(dir: &Path) -> Result<RecordingSummary, RecordingError> {
    let files = bag_files(dir)?;
    let mut tally = Tally::default();
    for path in &files {
        crate::store::recording::error::guard_mcap(path, || summarize_file(path, &mut tally))?;
    }
    tally.marks.sort_unstable();
    tally.marks.dedup();
    // A frame per colour image; the compressed ones count when there are no raw ones, as the
    // reader reads them.
    let count = |topic| tally.topics.get(topic).map_or(0, |(_, n)| *n);
    let frame_count = match count(COLOR_IMAGE) {
        0 => count(COLOR_COMPRESSED),
        raw => raw,
    };
    Ok(RecordingSummary {
        dir: dir.to_owned(),
        topics: tally
            .topics
            .into_iter()
            .map(|(name, (type_name, message_count))| TopicSummary {
                name,
                type_name,
                message_count,
            })
            .collect(),
        frame_count,
        first_ns: tally.first,
        last_ns: tally.last,
        keyframe_marks: tally.marks,
    })
}

fn mcap_error(path: &Path) -> impl Fn(mcap::McapError) -> RecordingError + '_ {
    move |source| RecordingError::Mcap {
        path: path.to_owned(),
        source,
    }
}

fn read_exact_at(file: &mut File, path: &Path, at: u64, len: usize) -> Result<Vec<u8>, RecordingError> {
    let mut buf = vec![0u8; len];
    file.seek(SeekFrom::Start(at))
        .and_then(|_| file.read_exact(&mut buf))
        .map_err(io_error(path))?;
    Ok(buf)
}

/// The summary section, after checking its CRC against the footer; `None` if there is none.
pub(crate) fn read_summary(
    path: &Path,
    file: &mut File,
    len: u64,
) -> Result<Option<mcap::Summary>, RecordingError> {
    let corrupt = mcap_error(path);
    // Footer record body (summary start, summary offset start, CRC) and the end magic.
    let tail_len = 20 + 8;
    if len < (8 + 9 + tail_len) as u64 {
        return Err(corrupt(mcap::McapError::UnexpectedEof));
    }
    let tail = read_exact_at(file, path, len - tail_len as u64, tail_len)?;
    if tail.get(20..) != Some(mcap::MAGIC) {
        return Err(corrupt(mcap::McapError::BadMagic));
    }
    let start = tail
        .get(0..8)
        .and_then(|b| b.try_into().ok())
        .map(u64::from_le_bytes);
    let crc = tail
        .get(16..20)
        .and_then(|b| b.try_into().ok())
        .map(u32::from_le_bytes);
    let (Some(start), Some(crc)) = (start, crc) else {
        return Err(corrupt(mcap::McapError::BadFooter));
    };
    // The CRC covers the summary section and the footer up to the CRC field.
    let crc_end = len - 8 - 4;
    if start != 0 && crc != 0 {
        if start >= crc_end || crc_end - start > RECORD_LIMIT as u64 {
            return Err(corrupt(mcap::McapError::BadFooter));
        }
        let bytes = read_exact_at(file, path, start, (crc_end - start) as usize)?;
        let calculated = crc32fast::hash(&bytes);
        if calculated != crc {
            return Err(corrupt(mcap::McapError::BadSummaryCrc {
                saved: crc,
                calculated,
            }));
        }
    }
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(RECORD_LIMIT),
    );
    while let Some(event) = reader.next_event() {
        match event.map_err(mcap_error(path))? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n)).map_err(io_error(path))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(io_error(path))?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

fn summarize_file(path: &Path, tally: &mut Tally) -> Result<(), RecordingError> {
    let (mut file, len) = open_mcap(path)?;
    let summary = read_summary(path, &mut file, len)?;
    let Some((summary, stats)) = summary.and_then(|s| s.stats.clone().map(|st| (s, st))) else {
        return linear_tally(path, file, tally);
    };
    let mut marks_channels = HashSet::new();
    let mut mark_count = 0u64;
    let mut channels: Vec<_> = summary.channels.values().collect();
    channels.sort_by_key(|c| c.id);
    for channel in channels {
        let kind = check_channel(path, channel)?;
        let count = stats
            .channel_message_counts
            .get(&channel.id)
            .copied()
            .unwrap_or(0);
        let type_name = channel.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
        tally.add_topic(&channel.topic, type_name, count);
        if kind == Kind::Keyframe {
            marks_channels.insert(channel.id);
            mark_count = mark_count.saturating_add(count);
        }
    }
    if stats.message_count > 0 {
        tally.add_times(stats.message_start_time, stats.message_end_time);
    }
    if mark_count == 0 {
        return Ok(());
    }
    let chunks: Vec<_> = summary
        .chunk_indexes
        .iter()
        .filter(|c| {
            c.message_index_offsets
                .keys()
                .any(|id| marks_channels.contains(id))
        })
        .collect();
    if chunks.is_empty() {
        // Marks outside chunks: only a linear read finds them.
        let mut marks = Tally::default();
        linear_tally(path, file, &mut marks)?;
        tally.marks.extend(marks.marks);
        return Ok(());
    }
    for index in chunks {
        let end = index.chunk_start_offset.checked_add(index.chunk_length);
        if end.is_none_or(|e| e > len) || index.chunk_length > RECORD_LIMIT as u64 || index.chunk_length < 9 {
            return Err(mcap_error(path)(mcap::McapError::BadIndex));
        }
        let bytes = read_exact_at(
            &mut file,
            path,
            index.chunk_start_offset,
            index.chunk_length as usize,
        )?;
        if bytes.first() != Some(&op::CHUNK) {
            return Err(mcap_error(path)(mcap::McapError::BadIndex));
        }
        // The chunk alone, through a linear reader with the same limits and CRC check as a
        // whole-file read (the crate's `ChunkReader` trusts the chunk's sizes).
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(RECORD_LIMIT),
        );
        let mut rest = bytes.as_slice();
        while let Some(event) = reader.next_event() {
            match event.map_err(mcap_error(path))? {
                LinearReadEvent::ReadRequest(n) => {
                    let (now, later) = rest.split_at(n.min(rest.len()));
                    reader.insert(now.len()).copy_from_slice(now);
                    reader.notify_read(now.len());
                    rest = later;
                }
                LinearReadEvent::Record { opcode, data } => {
                    if let Record::Message { header, data } =
                        mcap::parse_record(opcode, data).map_err(mcap_error(path))?
                        && marks_channels.contains(&header.channel_id)
                    {
                        let mark: Header =
                            saner_shared::ros::decode(&data).map_err(|source| RecordingError::Decode {
                                path: path.to_owned(),
                                topic: KEYFRAME.to_owned(),
                                log_time_ns: header.log_time,
                                source,
                            })?;
                        tally
                            .marks
                            .push(stamp_of(path, KEYFRAME, header.log_time, &mark.stamp)?);
                    }
                }
            }
        }
    }
    Ok(())
}

/// Count every message of the file, decoding only the keyframe marks.
fn linear_tally(path: &Path, file: File, tally: &mut Tally) -> Result<(), RecordingError> {
    let mut checked: BTreeMap<u16, Kind> = BTreeMap::new();
    for message in strict_message_reader(file) {
        let message = message.map_err(mcap_error(path))?;
        let channel = &message.channel;
        let kind = match checked.get(&channel.id) {
            Some(&kind) => kind,
            None => {
                let kind = check_channel(path, channel)?;
                checked.insert(channel.id, kind);
                kind
            }
        };
        let type_name = channel.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
        tally.add_topic(&channel.topic, type_name, 1);
        tally.add_times(message.log_time, message.log_time);
        if kind == Kind::Keyframe {
            let mark: Header = decode_message(path, &message)?;
            tally
                .marks
                .push(stamp_of(path, KEYFRAME, message.log_time, &mark.stamp)?);
        }
    }
    Ok(())
}
