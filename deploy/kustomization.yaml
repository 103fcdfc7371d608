# kubectl apply -k deploy/   (after: python -m subcdm.orchestrator.deployment.acl secrets --out deploy/secrets
#                              and pushing the image built from deploy/Dockerfile)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: subcdm
resources:
  - k8s/namespace.yaml
  - k8s/router.yaml
  - k8s/run.yaml
  - k8s/agents.yaml
generatorOptions:
  disableNameSuffixHash: true
configMapGenerator:
  - name: subcdm-router-config
    files: [router.json5=zenoh/router.json5]
secretGenerator:
  - name: subcdm-router-credentials
    files: [credentials.txt=secrets/router.txt]
  - name: subcdm-orchestrator-credentials
    files: [credentials.txt=secrets/orchestrator.txt]
  - name: subcdm-world-credentials
    files: [credentials.txt=secrets/world.txt]
  - name: subcdm-gate-credentials
    files: [credentials.txt=secrets/gate.txt]
  - name: subcdm-claim-credentials
    files: [credentials.txt=secrets/claim.txt]
  - name: subcdm-robot-credentials      # only for SUBCDM_ROBOT_ID=hostname (see k8s/agents.yaml)
    files: [credentials.txt=secrets/robots.txt]
images:
  - name: subcdm
    newName: subcdm        # your registry, e.g. registry.example.org/subcdm
    newTag: latest
