apiVersion: v1
kind: Namespace
metadata:
  name: unrealnet
  labels:
    app.kubernetes.io/part-of: unrealnet
    # The unrealnet pods meet the "restricted" Pod Security profile (non-root,
    # read-only root file system, no capabilities, RuntimeDefault seccomp);
    # so is zenohd as configured in zenohd.yaml, but that third-party image
    # is not tested non-root here, hence enforce "baseline" and only warn and
    # audit on "restricted". Raise enforce to restricted once it runs.
    pod-security.kubernetes.io/enforce: baseline
    pod-security.kubernetes.io/warn: restricted
    pod-security.kubernetes.io/audit: restricted
