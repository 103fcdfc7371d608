# The robots: a StatefulSet, so pod subcdm-agent-<k> is robot k.
# SUBCDM_ROBOT_ID=claim:hostname asks the orchestrator for the id of the pod's
# ordinal, with that robot's password: the pods hold only the "claim"
# credential, never another robot's password. (SUBCDM_ROBOT_ID=hostname with
# the subcdm-robot-credentials secret works without the claim step, but then
# every pod can read every robot's password.) replicas = the orchestrator's --robots.
apiVersion: v1
kind: Service
metadata:
  name: subcdm-agent
  namespace: subcdm
spec:
  clusterIP: None          # headless: the StatefulSet's network identity only
  selector: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: agent}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: subcdm-agent
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: agent}
spec:
  serviceName: subcdm-agent
  replicas: 100
  podManagementPolicy: Parallel     # start all robots at once, not one by one
  selector:
    matchLabels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: agent}
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: agent}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: agent
          image: subcdm:latest
          args: ["agent"]
          envFrom:
            - configMapRef: {name: subcdm-run}
          env:
            - {name: SUBCDM_ROBOT_ID, value: "claim:hostname"}
            - {name: SUBCDM_CREDENTIALS, value: /etc/subcdm/credentials.txt}
            # the claimant's random nonce, kept across container restarts in the pod
            - {name: SUBCDM_CLAIM_NONCE_FILE, value: /var/lib/subcdm/claim-nonce}
          resources:
            requests: {cpu: 20m, memory: 32Mi}
            limits: {memory: 128Mi}
          volumeMounts:
            - {name: credentials, mountPath: /etc/subcdm, readOnly: true}
            - {name: state, mountPath: /var/lib/subcdm}
      volumes:
        - name: state
          emptyDir: {}
        - name: credentials
          secret: {secretName: subcdm-claim-credentials, defaultMode: 0400}
