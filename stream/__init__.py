"""siwnet-stream's parts: live frames in, friction records out, at a bounded frame age.

sources.py opens a camera, a stream URL, a video file or a watch folder (one module per
kind: mjpeg_source, video_source, video_file, folder_source); capture.py reads it on its
own thread (reconnecting with backoff) into latest_frame.py's slot, which
always holds the newest frame; loop.py takes the newest frame when the model is free and
turns it into a record (records.py) with its health (health.py), sent as JSON lines or CSV
rows (csv_records.py; fsynced by file_sync.py), UDP datagrams, E2E-protected CAN frames
(can_output.py, siwnet.dbc; the receiver's check in can_receiver.py) or SOME/IP notifications
(someip_output.py). Imports the runtime, calibration and
the bundled models and cameras; only commands import this package.
"""
