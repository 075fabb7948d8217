# A ticker, recorded: the tests forge messages with stamps the file could not hold.
namespace: untrusted_rec
grace_s: 2.0
nodes:
  - name: ticker
    plugin: ticker
    params: {rate_hz: 20}
recording:
  enabled: true
  path: untrusted.mcap        # the tests set recording.path (or --record)
