# The Zenoh router (eclipse/zenoh) with the access-control config of
# deploy/zenoh/router.json5 and the credentials dictionary.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: subcdm-router
  namespace: subcdm
  labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: router}
  template:
    metadata:
      labels: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: router}
    spec:
      containers:
        - name: zenohd
          image: eclipse/zenoh:1.10.2
          args: ["-c", "/etc/zenoh/router.json5"]
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          volumeMounts:
            - {name: config, mountPath: /etc/zenoh/router.json5, subPath: router.json5, readOnly: true}
            - {name: credentials, mountPath: /etc/zenoh/credentials.txt, subPath: credentials.txt, readOnly: true}
          readinessProbe:
            tcpSocket: {port: 7447}
            periodSeconds: 2
      volumes:
        - name: config
          configMap: {name: subcdm-router-config}
        - name: credentials
          secret: {secretName: subcdm-router-credentials, defaultMode: 0400}
---
# Robots on machines outside the cluster connect to a node's port 30447
# (or change the type to LoadBalancer).
apiVersion: v1
kind: Service
metadata:
  name: subcdm-router
  namespace: subcdm
spec:
  type: NodePort
  selector: {app.kubernetes.io/name: subcdm, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: 7447, nodePort: 30447, protocol: TCP}
