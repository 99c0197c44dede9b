"""One session per browser tab: settings, registry, control loop (thread or process), input, engines."""
