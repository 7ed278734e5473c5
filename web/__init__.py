"""Browser pages served by the standard library's HTTP server: the calibration editor
(`siwnet calibrate web`) and the live view of a stream (`siwnet-stream --http`).

Plain HTML, CSS and JavaScript files shipped beside this code; nothing to build."""
