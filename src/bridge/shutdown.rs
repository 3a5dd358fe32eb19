//! The one stop signal of the bridge's tasks: `fly` holds the [`Trigger`],
//! every task a [`Shutdown`] it `select!`s on beside its input.

use tokio::sync::watch;

/// Fires every [`Shutdown`] made with it (also when dropped).
#[derive(Debug)]
pub struct Trigger(watch::Sender<bool>);

/// Completes once the [`Trigger`] fired or is gone.
#[derive(Debug, Clone)]
pub struct Shutdown(watch::Receiver<bool>);

/// A trigger and its first listener (clone it for the others).
pub fn channel() -> (Trigger, Shutdown) {
    let (tx, rx) = watch::channel(false);
    (Trigger(tx), Shutdown(rx))
}

impl Trigger {
    /// Tells every task to stop.
    pub fn fire(&self) {
        self.0.send_replace(true);
    }
}

impl Shutdown {
    /// Waits for the stop.
    pub async fn wait(&mut self) {
        let _ = self.0.wait_for(|stop| *stop).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn fires_every_listener_and_a_dropped_trigger_stops_too() {
        let (trigger, mut a) = channel();
        let mut b = a.clone();
        trigger.fire();
        a.wait().await;
        b.wait().await;
        let (trigger, mut c) = channel();
        drop(trigger);
        c.wait().await;
    }
}
