//! One trainer per memory file: a second one is refused with a clear error instead of
//! writing the same episode's records twice.

use evaluation::{TrainError, TrainLock};

#[test]
fn a_second_trainer_on_the_same_memory_is_refused_until_the_first_is_gone() {
    let dir = std::env::temp_dir().join(format!("ar-train-lock-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let memory = dir.join("memory.sqlite");
    let first = TrainLock::acquire(&memory).expect("the first trainer locks");
    match TrainLock::acquire(&memory) {
        Err(TrainError::Busy { path, lock }) => {
            assert_eq!(path, memory);
            assert!(
                lock.ends_with("memory.sqlite.train.lock"),
                "{}",
                lock.display()
            );
        }
        other => panic!("a second trainer must be refused, got {other:?}"),
    }
    let message = TrainLock::acquire(&memory).expect_err("busy").to_string();
    assert!(message.contains("another `train` is writing"), "{message}");
    // Another memory file is not affected.
    let _other = TrainLock::acquire(&dir.join("other.sqlite")).expect("independent");
    drop(first);
    let _again = TrainLock::acquire(&memory).expect("free once the first trainer is gone");
    let _ = std::fs::remove_dir_all(&dir);
}
