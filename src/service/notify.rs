//! systemd notification: READY, WATCHDOG, STOPPING over NOTIFY_SOCKET (issue 4).
