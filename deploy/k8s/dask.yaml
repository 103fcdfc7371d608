# A Dask cluster for `subcdm sweep --cluster` (deploy/README.md, "Sweeps on a Dask cluster"):
#   kubectl apply -f deploy/k8s/namespace.yaml -f deploy/k8s/dask.yaml
#   kubectl -n subcdm port-forward svc/subcdm-dask-scheduler 8786:8786 &
#   subcdm sweep sweeps/paper-ratio.toml --cluster tcp://127.0.0.1:8786 --out results/ratio.jsonl
# Not part of deploy/kustomization.yaml (one emulator run over Zenoh): a sweep needs no
# router, no credentials and no run id. The image is the subcdm image (deploy/Dockerfile,
# which installs the cluster extra); its entrypoint runs `dask ...` as a command. Set the
# image to your registry's, e.g. kubectl -n subcdm set image deploy -l
# app.kubernetes.io/part-of=subcdm-dask '*=registry.example.org/subcdm:latest'.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: subcdm-dask-scheduler
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-scheduler,
           app.kubernetes.io/part-of: subcdm-dask}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-scheduler}
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-scheduler,
               app.kubernetes.io/part-of: subcdm-dask}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: scheduler
          image: subcdm:latest
          args: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
          ports:
            - {name: dask, containerPort: 8786}
            - {name: http, containerPort: 8787}
          readinessProbe:
            tcpSocket: {port: 8786}
            periodSeconds: 5
          resources:
            requests: {cpu: 500m, memory: 512Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: subcdm-dask-scheduler
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-scheduler}
spec:
  selector: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-scheduler}
  ports:
    - {name: dask, port: 8786, targetPort: 8786}
    - {name: http, port: 8787, targetPort: 8787}
---
# In-process runs: one single-threaded worker per pod and per requested core (a run is
# pure Python; threads of one process would share one GIL). Scale with the cores you have:
#   kubectl -n subcdm scale deploy/subcdm-dask-worker --replicas 32
apiVersion: apps/v1
kind: Deployment
metadata:
  name: subcdm-dask-worker
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-worker,
           app.kubernetes.io/part-of: subcdm-dask}
spec:
  replicas: 4
  selector:
    matchLabels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-worker}
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-worker,
               app.kubernetes.io/part-of: subcdm-dask}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: worker
          image: subcdm:latest
          args: ["dask", "worker", "tcp://subcdm-dask-scheduler:8786", "--nworkers", "1",
                 "--nthreads", "1", "--memory-limit", "1GiB", "--no-dashboard"]
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 1536Mi}
---
# Emulator runs (--engine emulator): one whole run (world, gate, router and one process per
# robot, ~2 cores and ~0.9 GB at 100 robots) per pod at a time, through the worker resource
# emulator=1 that every such task asks for. In-process tasks may run here too.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: subcdm-dask-emulator
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-emulator,
           app.kubernetes.io/part-of: subcdm-dask}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-emulator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: dask-emulator,
               app.kubernetes.io/part-of: subcdm-dask}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: worker
          image: subcdm:latest
          # the robots' memory is their own processes', not the worker's: no Dask memory limit
          args: ["dask", "worker", "tcp://subcdm-dask-scheduler:8786", "--nworkers", "1",
                 "--nthreads", "1", "--resources", "emulator=1", "--memory-limit", "0",
                 "--no-dashboard"]
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 3Gi}
