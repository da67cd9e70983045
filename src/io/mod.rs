//! Scan and cloud readers (filled by the readers work).
