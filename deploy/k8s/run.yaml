# One run: orchestrator, world and range gate as Jobs (they end with the run).
apiVersion: v1
kind: ConfigMap
metadata:
  name: subcdm-run
  namespace: subcdm
data:
  SUBCDM_RUN: swarm-1
  SUBCDM_CONNECT: tcp/subcdm-router:7447
  SUBCDM_CONFIG_TIMEOUT_S: "600"
---
apiVersion: batch/v1
kind: Job
metadata:
  name: subcdm-orchestrator
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: orchestrator}
spec:
  backoffLimit: 0
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: orchestrator}
    spec:
      restartPolicy: Never
      # the image starts as root only to hand a compose secret over (deploy/entrypoint.sh);
      # here the secret volume is readable as is, so the pod runs as the image's user
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: orchestrator
          image: subcdm:latest
          args: ["orchestrator", "--external-agents", "--external-world", "--robots", "100",
                 "--strategy", "distributed", "--black", "0.44", "--seed", "7",
                 "--start-timeout", "600", "--out", "/results", "--quiet"]
          envFrom:
            - configMapRef: {name: subcdm-run}
          env:
            - {name: SUBCDM_CREDENTIALS, value: /etc/subcdm/credentials.txt}
          volumeMounts:
            - {name: credentials, mountPath: /etc/subcdm, readOnly: true}
            - {name: results, mountPath: /results}
      volumes:
        - name: credentials
          secret: {secretName: subcdm-orchestrator-credentials, defaultMode: 0400}
        - name: results
          emptyDir: {}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: subcdm-world
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: world}
spec:
  backoffLimit: 0
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: world}
    spec:
      restartPolicy: Never
      # the image starts as root only to hand a compose secret over (deploy/entrypoint.sh);
      # here the secret volume is readable as is, so the pod runs as the image's user
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: world
          image: subcdm:latest
          args: ["world"]
          envFrom:
            - configMapRef: {name: subcdm-run}
          env:
            - {name: SUBCDM_CREDENTIALS, value: /etc/subcdm/credentials.txt}
          volumeMounts:
            - {name: credentials, mountPath: /etc/subcdm, readOnly: true}
      volumes:
        - name: credentials
          secret: {secretName: subcdm-world-credentials, defaultMode: 0400}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: subcdm-gate
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: gate}
spec:
  backoffLimit: 0
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: gate}
    spec:
      restartPolicy: Never
      # the image starts as root only to hand a compose secret over (deploy/entrypoint.sh);
      # here the secret volume is readable as is, so the pod runs as the image's user
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: gate
          image: subcdm:latest
          args: ["gate"]
          envFrom:
            - configMapRef: {name: subcdm-run}
          env:
            - {name: SUBCDM_CREDENTIALS, value: /etc/subcdm/credentials.txt}
          volumeMounts:
            - {name: credentials, mountPath: /etc/subcdm, readOnly: true}
      volumes:
        - name: credentials
          secret: {secretName: subcdm-gate-credentials, defaultMode: 0400}
