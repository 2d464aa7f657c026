"""The headset page: its server, its wire format and its built JS (static/)."""
