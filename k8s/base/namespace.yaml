# Pod Security Admission enforces the "restricted" profile on every pod of the namespace: non-root, no privilege
# escalation, all capabilities dropped, the runtime's seccomp profile.
apiVersion: v1
kind: Namespace
metadata:
  name: pico
  labels:
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/enforce-version: latest
    pod-security.kubernetes.io/warn: restricted
