//! The threads that decode `/act`'s camera images. They drain one queue back to back, so no
//! decoder idles while an image waits: with a semaphore in front of tokio's blocking pool, a
//! freed slot stayed idle until the HTTP worker came round to poll the next waiter
//! (`docs/serving.md`).

use std::panic::{catch_unwind, AssertUnwindSafe};

type Job = Box<dyn FnOnce() + Send>;

/// A decode that did not return: it panicked, or the pool is shutting down.
#[derive(Debug, thiserror::Error)]
#[error("a decoding thread failed: {0}")]
pub struct DecodeFailed(&'static str);

/// `threads` decoding threads; they end when the pool is dropped and the queue is empty.
pub struct DecodePool {
    queue: flume::Sender<Job>,
    threads: usize,
}

impl DecodePool {
    pub fn new(threads: usize) -> std::io::Result<DecodePool> {
        let threads = threads.max(1);
        let (queue, jobs) = flume::unbounded::<Job>();
        for i in 0..threads {
            let jobs = jobs.clone();
            std::thread::Builder::new()
                .name(format!("decode-{i}"))
                .spawn(move || {
                    while let Ok(job) = jobs.recv() {
                        job();
                    }
                })?;
        }
        Ok(DecodePool { queue, threads })
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `decode` on the next free decoding thread.
    pub async fn run<T: Send + 'static>(
        &self,
        decode: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, DecodeFailed> {
        let (done, result) = tokio::sync::oneshot::channel();
        let job: Job = Box::new(move || {
            let _ = done.send(catch_unwind(AssertUnwindSafe(decode)));
        });
        self.queue
            .send(job)
            .map_err(|_| DecodeFailed("the pool has stopped"))?;
        match result.await {
            Ok(Ok(value)) => Ok(value),
            Ok(Err(_)) => Err(DecodeFailed("it panicked")),
            Err(_) => Err(DecodeFailed("the pool has stopped")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn decodes_run_side_by_side_and_a_panic_is_an_error() {
        let pool = DecodePool::new(2).unwrap();
        // Both must be running at once for either to pass its barrier.
        let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
        let (a, b) = (barrier.clone(), barrier);
        let (x, y) = tokio::join!(
            pool.run(move || {
                a.wait();
                1
            }),
            pool.run(move || {
                b.wait();
                2
            })
        );
        assert_eq!((x.unwrap(), y.unwrap()), (1, 2));
        let failed = pool.run(|| -> u8 { panic!("bad image") }).await;
        assert!(failed.is_err());
        assert_eq!(
            pool.run(|| 3).await.unwrap(),
            3,
            "the thread survives a panic"
        );
    }
}
